# Parameters of estimator_node (relloc_ros), every one at its default.
#   ros2 run relloc_ros estimator_node --ros-args --params-file config/estimator.yaml
#   ros2 launch relloc_ros sim_estimator.launch.py      (passes this file, then the overrides)
# The names are the fields of relloc_ros.core.config.EstimatorConfig; the meanings below are
# its FIELD_DOCS. The node declares typed parameters; an integer for a double (50, or [1, 0, 0,
# 0.5]) is taken as that double. Write exponents with a dot and a sign (1.0e-5), which YAML
# readers other than rcl's also take as a number. Units and frames follow REP-103.
estimator_node:
  ros__parameters:
    # Filter: the invariant EKF (paper section III), the EKF (II-B), or the scheduled-gain
    # observer (iekf_scheduled: the IEKF, then gains and covariance looked up in gain_table
    # once the gain has converged).
    # Allowed: 'iekf', 'ekf' or 'iekf_scheduled'. Default: iekf.
    filter: iekf
    # Relative sensor: range/azimuth/elevation on topic range_bearing, or a relative position on
    # topic relative_position.
    # Allowed: 'range_bearing' or 'position'. Default: range_bearing.
    measurement_model: range_bearing
    # Rate of the predict/update/publish timer (Hz), on the node clock.
    # Allowed: 0.1 to 1000. Default: 50.0.
    frequency: 50.0
    # Continuous-time noise density of (w_vx, w_vy, w_vz, w_w) on the target twist, target frame
    # (m^2/s, m^2/s, m^2/s, rad^2/s); discrete covariance is this times dt.
    # Allowed: 4 values >= 0. Default: [0.005, 1.0e-5, 1.0e-5, 0.02].
    process_noise: [0.005, 1.0e-5, 1.0e-5, 0.02]
    # Variances of range (m^2), azimuth (rad^2), elevation (rad^2).
    # Allowed: 3 values > 0. Default: [0.01, 0.0025, 0.0025].
    measurement_noise: [0.01, 0.0025, 0.0025]
    # Variances of the relative position sensor x, y, z (m^2).
    # Allowed: 3 values > 0. Default: [0.05, 0.05, 0.05].
    position_noise: [0.05, 0.05, 0.05]
    # Initial x, y, z (m) of the target in the local frame and relative heading theta (rad); with
    # init_from_first_sighting only theta is used.
    # Allowed: 4 values. Default: [1.0, 0.0, 0.0, 0.0].
    initial_state: [1.0, 0.0, 0.0, 0.0]
    # Variances of initial_state (m^2, m^2, m^2, rad^2).
    # Allowed: 4 values > 0. Default: [1.0, 1.0, 1.0, 1.0].
    initial_covariance: [1.0, 1.0, 1.0, 1.0]
    # frame_id of the published estimate (the local robot body frame).
    # Allowed: non-empty. Default: base_link.
    local_frame: base_link
    # IEKF range-bearing update: converted (the paper's, to a position with noise J R J^T) or
    # direct (raw innovation); the EKF always linearizes h directly.
    # Allowed: 'converted' or 'direct'. Default: converted.
    range_bearing_form: converted
    # Process noise source: fixed (process_noise), odometry (from the twists' variances, G Q_u
    # G^T), auto (odometry when both odometries carry a variance).
    # Allowed: 'fixed', 'odometry' or 'auto'. Default: auto.
    process_noise_mode: auto
    # Variances of the local twist (vx, vy, vz, wz) per odometry sample ((m/s)^2, (rad/s)^2), used
    # when an Odometry message carries no twist covariance.
    # Allowed: 4 values >= 0. Default: [0.0, 0.0, 0.0, 0.0].
    local_twist_variance: [0.0, 0.0, 0.0, 0.0]
    # As local_twist_variance, for the target robot.
    # Allowed: 4 values >= 0. Default: [0.0, 0.0, 0.0, 0.0].
    target_twist_variance: [0.0, 0.0, 0.0, 0.0]
    # Density added to the odometry-derived process noise, target frame (units of process_noise):
    # slip and timing errors the twist variances do not cover.
    # Allowed: 4 values >= 0. Default: [0.0, 0.0, 0.0, 0.0].
    process_noise_floor: [0.0, 0.0, 0.0, 0.0]
    # Start at the first sighting (position from it, heading initial_state[3] with variance
    # init_heading_variance) instead of at initial_state.
    # Default: true.
    init_from_first_sighting: true
    # Heading variance (rad^2) when starting from a sighting; pi^2/3 is a uniform heading.
    # Allowed: > 0. Default: 3.289868133696453 (pi^2/3).
    init_heading_variance: 3.289868133696453
    # Reject a sighting whose normalized innovation squared exceeds this (chi-square, 3 dof: 16.27
    # is the 99.9% quantile); 0 disables the gate.
    # Allowed: >= 0. Default: 0.0.
    gate_threshold: 0.0
    # Seconds without odometry or sightings before the node warns; a robot whose odometry has
    # been silent this long is then taken as stopped with an unknown twist (next key).
    # Allowed: > 0. Default: 1.0.
    sensor_timeout: 1.0
    # Camera range calibration [k0, k2]: a range-bearing sighting's range r becomes
    # r (1 + k0 + k2 azimuth^2), local and reciprocal sightings (config/mrclam.yaml has one).
    # Allowed: 2 values. Default: [0.0, 0.0] (no correction).
    range_correction: [0.0, 0.0]
    # Range noise growing with range [s0 (m), k]: range variance s0^2 + (k r)^2 instead of
    # measurement_noise[0].
    # Allowed: 2 values >= 0. Default: [0.0, 0.0] (measurement_noise).
    range_noise_model: [0.0, 0.0]
    # Seconds by which the odometry leads the motion it reports: a twist stamped s holds from
    # s + odometry_delay (negative: it lags; every sample is then replayed from the history).
    # Allowed: -2 to 2. Default: 0.0.
    odometry_delay: 0.0
    # Seconds by which sightings lag the moment they show (camera latency): a sighting stamped
    # s, local or reciprocal, is applied at s - sighting_delay (before the filter's time: as a
    # late input, from the history; negative: after its stamp).
    # Allowed: -2 to 2. Default: 0.0.
    sighting_delay: 0.0
    # Odometry calibration [linear, angular]: both robots' velocities and yaw rates are
    # multiplied by these (their variances by the squares).
    # Allowed: 2 values > 0. Default: [1.0, 1.0].
    odometry_scale: [1.0, 1.0]
    # Variances (vx, vy, vz, wz; (m/s)^2, (rad/s)^2) of a robot's unknown twist during an
    # odometry dropout, added to the square of its last twist; the covariance then grows with
    # the square of the time (README "Dropouts").
    # Allowed: 4 values >= 0. Default: [0.25, 0.25, 0.25, 0.25].
    dropout_twist_variance: [0.25, 0.25, 0.25, 0.25]
    # Most inputs buffered between ticks; beyond it the oldest is dropped and counted.
    # Allowed: 1 to 10000000. Default: 10000.
    queue_limit: 10000
    # Also fuse the target's range-bearing sightings of the local robot (topic
    # target/range_bearing, target frame, noise measurement_noise); with the local sightings they
    # constrain the relative heading directly. Allowed: true or false. Default: false.
    use_reciprocal: false
    # Restart from the sighting (position from it, heading kept with variance
    # init_heading_variance) after this many consecutive gated sightings: the filter is lost. 0
    # never restarts. Allowed: 0 to 1000. Default: 0.
    reinit_after_gated: 0
    # With reinit_after_gated: one gated own sighting restarts at once when the position sigma
    # of the estimate (m, the square root of its x and y variances summed) is at least this: a
    # filter that unsure which still refuses the sighting does not know where the target is
    # (after a long dead-reckoned gap, where a linearized update cannot bring it back). 0: only
    # reinit_after_gated gated sightings in a row restart. Allowed: >= 0. Default: 0.0.
    lost_position_sigma: 0.0
    # Odometry noise that grows with motion: each twist component (vx, vy, vz, wz) adds gain x
    # |component| to its noise density, i.e. variance per metre travelled (m^2/m) or per radian
    # turned (rad^2/rad); used in odometry mode. Allowed: 4 values >= 0. Default: [0.0, 0.0,
    # 0.0, 0.0].
    local_twist_noise_gain: [0.0, 0.0, 0.0, 0.0]
    # As local_twist_noise_gain, for the target robot. Allowed: 4 values >= 0. Default: [0.0,
    # 0.0, 0.0, 0.0].
    target_twist_noise_gain: [0.0, 0.0, 0.0, 0.0]
    # Odometry with a speed above this (m/s) is refused as absurd. Allowed: > 0. Default: 50.0.
    max_speed: 50.0
    # Odometry with |yaw rate| above this (rad/s) is refused. Allowed: > 0. Default: 20.0.
    max_yaw_rate: 20.0
    # Sightings farther than this (m) are refused. Allowed: > 0. Default: 1000.0.
    max_range: 1000.0
    # Seconds of past inputs kept so that a late input (stamped before the filter time) is
    # applied at its stamp and the later ones replayed; older ones are refused. 0 keeps none.
    # Allowed: 0 to 600. Default: 2.0.
    history_length: 2.0
    # Node only: a sighting whose frame_id is empty or not local_frame is ignored (no check),
    # warned about and used, or rejected; warn and reject count it as frame_id_mismatch.
    # Allowed: 'ignore', 'warn' or 'reject'. Default: warn.
    frame_id_policy: warn
    # Node only: inputs stamped more than this (s) ahead of the node clock are refused
    # (stamp_in_future). Allowed: 0 to 86400. Default: 0.5.
    future_tolerance: 0.5
    # Node only: also estimate and publish as each local sighting arrives (the estimate at the
    # node clock), besides every tick: the lowest latency from a sighting to an estimate, at the
    # cost of an output rate of frequency plus the sighting rate. Allowed: true or false.
    # Default: false.
    publish_on_sighting: false
    # A node tick more than this many seconds after the previous one (the clock jumped forward)
    # resets the estimator instead of predicting across the gap. Allowed: > 0. Default: 10.0.
    max_time_jump: 10.0
    # filter iekf_scheduled: the table of steady-state gains (JSON, written by relloc gains
    # --out); refused when its noise or sensor differs from this configuration. Default: ''.
    gain_table: ''
    # filter iekf_scheduled: switch to the table once the IEKF gain is within this fraction
    # (Frobenius norm) of the tabulated one. Allowed: > 0 and <= 1. Default: 0.05.
    schedule_threshold: 0.05
    # Self-check: sightings per window of the mean NIS, compared with its 99% chi-square band
    # (/diagnostics; relloc eval without ground truth). Allowed: 1 to 100000. Default: 20.
    nis_window: 20
    # Self-check: WARN overconfident (underconfident) when this many consecutive windows of
    # nis_window sightings lie above (below) the band, or this many consecutive checks of the
    # P-scale Z (one per window) lie above (below) its bound. Allowed: 1 to 1000. Default: 3.
    nis_alarm_windows: 3
    # Self-check: the P-scale Z (a score test of the scale of the covariance, which sees a
    # process noise set too large) is taken over the last this many sightings (all of them
    # until there are this many), against its 99% normal bound. Allowed: 1 to 1000000.
    # Default: 1000.
    pscale_window: 1000
    # Team mode: a teammate without a sighting that fixes it (its own, its reciprocal, or a
    # teammate's of it) for this many seconds is lost: reported (WARN) with its grown
    # covariance, and restarted from the next sighting of it; 0 never loses one. Allowed: >= 0.
    # Default: 30.0.
    target_lost_timeout: 30.0
    # Start and restart with this many heading hypotheses, evenly spaced on the circle around
    # the start heading and weighted by its variance (a Gaussian sum, one filter each, weighted
    # by their innovations, pruned below 0.001 and merged once their spread is no wider than
    # one of them); the best is published, with a covariance that covers the spread. 1 starts a
    # single filter. Pairwise estimator only: team mode starts each teammate as one Gaussian.
    # Allowed: 1 to 36. Default: 1.
    heading_hypotheses: 1
    # With reinit_after_gated: keep the estimate a restart replaces, predicted along, and go
    # back to it (counted misidentified) when a sighting, own or reciprocal, agrees with it and
    # not with the restart: the gated run was something else read as the target. The restart
    # holds once it alone has taken reinit_after_gated sightings, or both agree. Pairwise
    # estimator only. Default: false.
    misidentification_check: false
    # With heading_hypotheses > 1 and init_from_first_sighting: the target's sighting of this
    # robot can start the filter too. It places the target on a ring around this robot (its
    # heading unknown): one hypothesis per heading, weighed by the sightings that follow; the
    # first of this robot's own sightings that they all refuse restarts the filter from it.
    # false waits for an own sighting and refuses the earlier reciprocal ones. Pairwise
    # estimator only. Default: false.
    start_from_reciprocal: false
    # Team mode: after a teammate's sighting (of this robot, or of another teammate) moves the
    # estimate, carry the covariance to the new estimate along a rotation of the whole team
    # about this robot, which such a sighting cannot see: that rotation keeps the variance it
    # had instead of gaining information the sighting does not carry. false keeps each block in
    # its own coordinates, as the pair filter does (with one teammate team mode is then the pair
    # filter). Team mode only. Default: true.
    team_covariance_transport: true
