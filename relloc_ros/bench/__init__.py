"""Benchmarks against side-by-side baselines, and the node load generator they use.

``benchmarks`` and ``nodeload`` start node processes but import no ROS code themselves;
``load`` and ``bare_subscriber`` are ROS processes (rclpy), started with ``python -m``.
"""
