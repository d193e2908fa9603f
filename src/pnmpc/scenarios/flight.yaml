# Fig. 7 of the paper: a gentler manoeuvre, following a marker on a figure
# eight; the solve times go into the histogram of the timing page.
name: flight
description: "Fig. 7: follow a marker on a slow figure eight and record the solve times"
platform: quad_x
duration_s: 30.0
control_rate_hz: 200
camera: {rate_hz: 60, latency_s: 0.01, pixel_noise: 0.5}
features:
  - {motion: figure_eight, center: [0, 0, 0], size: 1.5, period_s: 12.0}
reference: {type: follow_feature, offset: [0, 0, 1.5]}
controller: {horizon_steps: 20, horizon_s: 1.0}
predictor: {model: constant_velocity, process_noise: 5.0}
