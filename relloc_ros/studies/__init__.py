"""Studies over many runs: the Monte Carlo study of the paper's scenarios, and UTIAS MRCLAM.

Pure numpy; no ROS imports.
"""
