# Fig. 6 of the paper: hover at a fixed point while the marker circles on a
# radius just outside the view at hover (1.4 m, against the 1.19-1.22 m the
# camera sees around the point below).  Run it with both platforms and compare:
#
#   pnmpc simulate circle-hover --platform quad_x --out runs/circle-quad
#   pnmpc simulate circle-hover --platform hex_tilted --out runs/circle-hex
#   pnmpc compare runs/circle-quad runs/circle-hex
#
# The underactuated quadrotor can only see the marker by moving towards it, so
# it flies a small circle of its own (about 0.2 m), tilted by the centripetal
# acceleration; the fully actuated hexarotor stays on the hover point and only
# tilts its camera towards the marker.
#
# The vehicle starts 0.3 m towards the marker so that the marker is in view from
# the first frame.  The perception cost only acts near the border of the view
# (c_beta_weight), and tilting is penalised (attitude weight), so that each
# platform does what the constraint requires and not more.  Values pinned.
name: circle-hover
description: "Fig. 6: hover while the marker circles just outside the view; run with quad_x and hex_tilted"
platform: quad_x
duration_s: 20.0
control_rate_hz: 200
camera: {rate_hz: 60, latency_s: 0.0, pixel_noise: 0.5, tag_size_m: 0.2}
features:
  - {motion: circle, center: [0, 0, 0], radius: 1.4, speed_mps: 4.0}
reference: {type: hover, position: [0, 0, 1.5], yaw: 0.0}
initial: {position: [0.3, 0.0, 1.5]}
controller:
  horizon_steps: 20
  horizon_s: 1.0
  input_bounds: motor_torque   # eq. 9: the motor torque is the decision variable, its range a box
  slack_l1: 200.0
  slack_l2: 10.0
  weights:
    position: [60, 60, 80]
    velocity: [3, 3, 3]
    attitude: [60, 60, 10]
    angular_rate: [1, 1, 1]
    acceleration: [0.05, 0.05, 0.05]
    angular_acceleration: [0.01, 0.01, 0.01]
    input_rate: 1.0e-4
    terminal_scale: 2.0
  c_beta_weight: {low: 0.0, high: 50.0, high_until_fraction: 0.0, low_from_fraction: 0.15}
predictor: {model: constant_acceleration, process_noise: 100.0, lost_after_s: 0.25, preview_s: 1.0}
