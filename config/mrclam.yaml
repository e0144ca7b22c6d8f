# Estimator parameters tuned on UTIAS MRCLAM Dataset 6 (relloc mrclam-report; see
# README "Real data"). Only what differs from config/estimator.yaml is set here.
# Tuned on Dataset 6 only; Dataset 7 is reported untuned.
/**:
  ros__parameters:
    # Camera range and bearing variances: robust sigmas measured against Vicon on D6 are 0.095 m and
    # 0.0066 rad, with heavy tails; doubled range variance and 4.5x bearing variance hold NEES.
    measurement_noise: [0.02, 0.0002, 0.0002]
    # The MRCLAM odometry carries no covariance: derive the process noise from the twist variances
    # below (G Q_u G^T).
    process_noise_mode: odometry
    # Chi-square 99.9% for 3 dof: rejects misread or occluded sightings.
    gate_threshold: 16.27
    # Per-sample twist variances (vx, vy, vz, wz) of the iRobot Create odometry at about 67 Hz
    # ((m/s)^2, (rad/s)^2); vy stands for wheel slip sideways. They stand in for errors that are
    # correlated over seconds (measured: heading error 0.054 rad after 5 s).
    local_twist_variance: [0.2, 0.005, 0.0, 0.6]
    # The same robots.
    target_twist_variance: [0.2, 0.005, 0.0, 0.6]
    # Fuse the target's sightings of the local robot (target/range_bearing).
    use_reciprocal: true
    # Restart from the sighting after 3 consecutive gated ones (the filter is lost).
    reinit_after_gated: 3
