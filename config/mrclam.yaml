# Estimator parameters tuned on UTIAS MRCLAM Dataset 6 (relloc mrclam-report; see
# README "Real data"). Only what differs from config/estimator.yaml is set here.
# Tuned on Dataset 6 only (calibration against its Vicon truth); Dataset 7 is reported untuned.
/**:
  ros__parameters:
    # Camera range calibration: the range error depends on where the barcode sits in the image
    # (+0.11 m near the centre, -0.18 m at +-0.5 rad); r (1 - 0.042 + 0.473 azimuth^2) brings the
    # range RMS from 0.117 to 0.044 m on D6.
    range_correction: [-0.042, 0.473]
    # Range noise after that correction grows with range: sigma^2 = 0.03^2 + (0.013 r)^2.
    range_noise_model: [0.03, 0.013]
    # Range variance unused (range_noise_model); bearing robust sigma 0.006 rad, 1e-4 rad^2
    # covers the tails.
    measurement_noise: [0.02, 0.0001, 0.0001]
    # The MRCLAM odometry leads the Vicon motion by about 0.2 s (yaw-rate correlation 0.59 at
    # no lag, 0.87 at 0.16-0.22 s) and over-reads distance and heading change by about 6%.
    odometry_delay: 0.2
    odometry_scale: [0.94, 0.94]
    # The cameras' latency: a sighting shows where the target was about 40 ms before its stamp
    # (relloc mrclam-calibrate on Dataset 6: the bearing residual against the truth's bearing
    # rate gives 39 ms over all five cameras, 40-42 ms for four of them; with it the bearing
    # residual's spread falls from 0.63 to 0.57 degrees). On Dataset 6 the medians right after
    # a sighting went from 0.080 to 0.077 m, NEES 2.33 to 2.06, inside the 95% bound 97.6% to
    # 98.6%; heading right after a sighting 10.57 to 10.57 degrees, over all time (mean) 11.42
    # to 11.44.
    sighting_delay: 0.04
    # The MRCLAM odometry carries no covariance: derive the process noise from the twist variances
    # below (G Q_u G^T).
    process_noise_mode: odometry
    # Chi-square 99.9% for 3 dof: rejects misread or occluded sightings.
    gate_threshold: 16.27
    # Per-sample twist variances (vx, vy, vz, wz) of the iRobot Create odometry at about 67 Hz
    # ((m/s)^2, (rad/s)^2); vy stands for wheel slip sideways. They stand in for errors that are
    # correlated over seconds (after the calibration above: heading drift 0.05 rad in 5 s).
    local_twist_variance: [0.1, 0.005, 0.0, 0.1]
    # The same robots.
    target_twist_variance: [0.1, 0.005, 0.0, 0.1]
    # Fuse the target's sightings of the local robot (target/range_bearing).
    use_reciprocal: true
    # Restart from the sighting after 3 consecutive gated ones (the filter is lost).
    reinit_after_gated: 3
    # ... and at once when the estimate's position sigma is 1.75 m or more: after a gap of
    # minutes the first sightings can fall outside a wide but wrong estimate, and three gated
    # ones in a row kept it (Dataset 6, 4->5 at 691 s: sigma 2.0 m, 2.6 m off; the pair's error
    # within 1 s after a sighting went from 0.326 m to below 0.3 m, the medians unchanged; 1.5 m
    # restarted 4->2 on a misread at 0.99 m).
    lost_position_sigma: 1.75
    # Team mode: a teammate unseen for 300 s is reported lost and restarted at its next
    # sighting. Between one robot's sightings of another there are gaps of 100-400 s here, and
    # a teammate dead-reckoned over them is still worth updating: with the default 30 s the
    # team's medians over all time (RMS, before team_covariance_transport) were 0.544 m and 19.0
    # degrees on Dataset 6 (tuned on), 0.594 m and 15.7 on Dataset 7; with 300 s 0.400 m and
    # 11.4, 0.502 m and 15.4.
    target_lost_timeout: 300.0
    # Start and restart as 12 heading hypotheses (a Gaussian sum; pairwise only). On Dataset 6
    # (tuned on) the medians went from 13.7 to 13.1 degrees right after a sighting and from
    # 0.675 m / 16.0 degrees to 0.651 m / 15.8 over all time, the other columns unchanged;
    # 8, 16 and 24 hypotheses gave 13.5, 14.1 and 13.6 degrees.
    heading_hypotheses: 12
    # Undo a restart that the next sightings contradict: on Dataset 6 robot 3 reads a
    # landmark as robot 2 three times in a row at 592 s, restarting its filter there; with the
    # check the pair 3->2's error over all time goes from 1.90 m to 1.35 m, the medians over
    # the 20 pairs unchanged.
    misidentification_check: true
    # Start from the first sighting of either robot: robot I often sees L for seconds to minutes
    # before L first sees I, and those sightings were refused. Started from them (a ring of the
    # 12 hypotheses), the filter knows the heading at L's first sighting. On Dataset 6 (tuned
    # on), scored from L's first sighting as before, the medians went from 13.1 to 10.6
    # degrees right after a sighting and from 15.8 to 14.9 degrees over all time, position
    # unchanged (0.440 m mean over all time); 68% of the squared heading error right after a
    # sighting had come from samples whose heading sigma was 60 degrees or more.
    start_from_reciprocal: true
