# Expected figures of test_eval_mrclam.py on UTIAS MRCLAM Dataset 6 with config/mrclam.yaml.
# The replay is deterministic; the measured values are in the comments. Errors get about 1.5x
# the measured value, NEES a band around it, counts a few either side. Bounds are inclusive.

# relloc mrclam D6 OUT --observer 5 --target 1, then
# relloc eval OUT --params-file config/mrclam.yaml --filter configured --json
# (every estimate at 50 Hz inside the Vicon span; NEES of x, y, z, heading: dof 4).
pair_5_1:
  position_rmse_m: {max: 0.95}       # measured 0.634
  heading_rmse_deg: {max: 23.5}      # measured 15.66
  nees_mean: {min: 0.6, max: 2.4}    # measured 1.212 (z is never wrong: about 3 if consistent)
  nees_in_95: {min: 0.90}            # measured 0.982
  updates: {min: 310, max: 321}      # measured 320 of 321 sightings (the first initializes)

# relloc mrclam-report D6 (default configuration): medians over the 20 ordered pairs of
# report.csv (samples at 10 Hz; "after": within 1 s of a sighting; NEES of x, y, heading: dof 3).
report_medians:
  pos_after_m: {max: 0.23}           # measured 0.1542
  head_after_deg: {max: 36.0}        # measured 24.09
  pos_all_m: {max: 1.47}             # measured 0.978
  head_all_deg: {max: 38.6}          # measured 25.74
  nees_after: {min: 1.5, max: 4.5}   # measured 2.914
  in95_after: {min: 0.85}            # measured 0.931
