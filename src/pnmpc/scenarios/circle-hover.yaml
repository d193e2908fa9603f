# Fig. 6 of the paper: hover at a fixed point while the marker circles on a
# radius just outside the view at hover.  Run it with --platform quad_x and
# --platform hex_tilted and compare: the hexarotor tilts, the quadrotor moves.
name: circle-hover
description: "Fig. 6: hover while the marker circles just outside the view; run with quad_x and hex_tilted"
platform: quad_x
duration_s: 20.0
control_rate_hz: 200
camera: {rate_hz: 60, latency_s: 0.0, pixel_noise: 0.5}
features:
  - {motion: circle, center: [0, 0, 0], radius: 1.4, speed_mps: 1.1}
reference: {type: hover, position: [0, 0, 1.5], yaw: 0.0}
controller: {horizon_steps: 20, horizon_s: 1.0}
predictor: {model: constant_velocity, process_noise: 5.0}
