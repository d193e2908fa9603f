# Fig. 5 of the paper: the quadrotor follows a marker that goes back and forth
# at increasing speed, 1.5 m above it.  Over 2 m the far end is outside the
# view while hovering above the near one (view radius 1.45 m * tan 40 deg = 1.22 m).
name: increasing-speed
description: "Fig. 5: quad_x 1.5 m above a marker going back and forth over 2 m, speed ramping up to 3 m/s"
platform: quad_x
duration_s: 20.0
control_rate_hz: 200
camera: {rate_hz: 60, latency_s: 0.0, pixel_noise: 0.5}
features:
  - {motion: back_and_forth, start: [0, 0, 0], end: [2, 0, 0], speed_start_mps: 0.3, speed_end_mps: 3.0, ramp_time_s: 15.0}
reference: {type: follow_feature, offset: [0, 0, 1.5]}
controller: {horizon_steps: 20, horizon_s: 1.0}
predictor: {model: constant_velocity, process_noise: 20.0}
