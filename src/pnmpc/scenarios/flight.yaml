# Fig. 7 of the paper: a gentler manoeuvre, like the real flight.  The
# quadrotor follows a marker on a slow figure eight (3 m x 1.5 m in 12 s,
# up to 1.1 m/s) with a camera that delivers its frames 10 ms late; the timing
# page shows the solve times along the run and their histogram.  Values pinned.
name: flight
description: "Fig. 7: follow a marker on a slow figure eight (10 ms camera latency) and record the solve times"
platform: quad_x
duration_s: 30.0
control_rate_hz: 200
camera: {rate_hz: 60, latency_s: 0.01, pixel_noise: 0.5, tag_size_m: 0.2}
features:
  - {motion: figure_eight, center: [0, 0, 0], size: 1.5, period_s: 12.0}
reference: {type: follow_feature, offset: [0, 0, 1.5], yaw: 0.0}
controller:
  horizon_steps: 20
  horizon_s: 1.0
  input_bounds: motor_torque   # eq. 9: the motor torque is the decision variable, its range a box
  slack_l1: 200.0
  slack_l2: 10.0
  weights:
    position: [60, 60, 80]
    velocity: [3, 3, 3]
    attitude: [3, 3, 10]
    angular_rate: [1, 1, 1]
    acceleration: [0.05, 0.05, 0.05]
    angular_acceleration: [0.01, 0.01, 0.01]
    input_rate: 1.0e-4
    terminal_scale: 2.0
  c_beta_weight: {low: 2.0, high: 400.0, high_until_fraction: 0.3, low_from_fraction: 0.8}
predictor: {model: constant_acceleration, process_noise: 100.0, lost_after_s: 0.25, preview_s: 1.0}
