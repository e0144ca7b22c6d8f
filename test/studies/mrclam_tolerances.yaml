# Expected figures of test_eval_mrclam.py on UTIAS MRCLAM Dataset 6 with config/mrclam.yaml.
# The replay is deterministic; the measured values are in the comments. Errors get about 1.5x
# the measured value, NEES a band around it, counts a few either side. Bounds are inclusive.

# relloc mrclam D6 OUT --observer 5 --target 1, then
# relloc eval OUT --params-file config/mrclam.yaml --filter configured --json
# (every estimate at 50 Hz inside the Vicon span; NEES of x, y, z, heading: dof 4).
pair_5_1:
  position_rmse_m: {max: 0.48}       # measured 0.317
  heading_rmse_deg: {max: 17.0}      # measured 11.23
  nees_mean: {min: 0.7, max: 2.7}    # measured 1.310 (z is never wrong: about 3 if consistent)
  nees_in_95: {min: 0.93}            # measured 0.992
  updates: {min: 310, max: 321}      # measured 320 of 321 sightings (the first initializes)

# relloc mrclam-report D6 (default configuration): medians over the 20 ordered pairs of
# report.csv (samples at 10 Hz; "after": within 1 s of a sighting; NEES of x, y, heading: dof 3).
# The targets: pos_after <= 0.12 m, head_after <= 20 deg, NEES in [1.5, 4.5], in 95% >=
# 0.95; the bounds below hold the project to them.
report_medians:
  pos_after_m: {max: 0.12}           # measured 0.0772
  pos_after_median_m: {max: 0.08}    # measured 0.0436
  head_after_deg: {max: 16.0}        # measured 10.57 (13.00 starting from own sightings only)
  pos_all_m: {max: 1.0}              # measured 0.639
  pos_all_mean_m: {max: 0.66}        # measured 0.4414
  head_all_deg: {max: 22.0}          # measured 14.90
  head_all_mean_deg: {max: 17.0}     # measured 11.44
  nees_after: {min: 1.5, max: 4.5}   # measured 2.06
  in95_after: {min: 0.95}            # measured 0.986
