"""The two filters, each readable as the paper's equations, and their compiled kernels.

``ekf`` (section II-B) and ``iekf`` (section III) state every step in numpy; ``kalman`` holds
what they share (the update's algebra, the filter interface); ``kernels`` is the same
mathematics compiled with numba, tested against the numpy steps. Nothing here imports rclpy.
"""
