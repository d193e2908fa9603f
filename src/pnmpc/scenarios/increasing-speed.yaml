# Fig. 5 of the paper: the quadrotor follows a marker that goes back and forth
# along 2 m at increasing speed, 1.5 m above it.  From 1.45 m (the camera's
# height) a 40 deg half-angle sees 1.22 m around the point below, so the far end
# is out of view while hovering above the near one.  The speed ramps from
# 0.3 m/s to 3 m/s over the whole run (peak accelerations near 9 m/s^2 at the
# ends): tracking x exactly would tilt the camera past the field of view, so the
# controller tracks x and modulates y and z (it climbs) to keep the marker in view.
#
# `pnmpc simulate increasing-speed --no-perception` is the ablation: without the
# constraint the marker leaves the view.
#
# Tuning notes (the values below are pinned so that a change of the library's
# defaults does not change this scenario):
# * constant-acceleration predictor: it sees the turn-arounds coming; with
#   constant velocity the preview overshoots every end by v*T and the vehicle,
#   once past the marker, cannot brake without turning the camera away from it;
# * horizon 0.5 s and a small terminal weight: the preview of a 3 m/s
#   back-and-forth is poor beyond ~0.3 s (0.15 m error at 0.25 s, 0.6 m at 0.5 s);
# * a stiff slack penalty, so that the field-of-view constraint is effectively hard;
# * input_rate 1e-3 rather than 1e-4: less thrust chatter from the 0.5 px camera
#   noise (thrust std over the first 5 s 0.48 N against 0.58 N) and x RMS 0.21 m
#   against 0.25 m, with the same minimum c_beta;
# * qp_mu0 300 rather than the NMPC's 100: the stiff slack makes HPIPM's FoV
#   multipliers large, and a larger initial barrier reaches them in fewer IPM
#   iterations (5.9 a step against 7.2 at qp_tol 1e-4, 11 % fewer instructions), with
#   the same minimum c_beta (docs/design.md, "A stiff slack costs IPM iterations");
# * qp_tol 1e-2 rather than the NMPC's 1e-4: HPIPM (speed_abs) stops at a larger
#   duality measure, 4.1 IPM iterations a step against 5.9, and the marker spends
#   less time just outside the cone (0.24-0.45 s against 0.81-1.30 s over seeds
#   0-3) with the same minimum c_beta and similar tracking; no plan left the motor's
#   torque range.  The price is accuracy: each QP is solved less exactly, and
#   small differences grow more (docs/design.md, "A looser QP tolerance").
name: increasing-speed
description: "Fig. 5: quad_x 1.5 m above a marker going back and forth over 2 m, speed ramping 0.3 -> 3 m/s"
platform: quad_x
duration_s: 20.0
control_rate_hz: 200
camera: {rate_hz: 60, latency_s: 0.0, pixel_noise: 0.5, tag_size_m: 0.2}
features:
  - {motion: back_and_forth, start: [0, 0, 0], end: [2, 0, 0], speed_start_mps: 0.3, speed_end_mps: 3.0, ramp_time_s: 20.0}
reference: {type: follow_feature, offset: [0, 0, 1.5], yaw: 0.0}
controller:
  horizon_steps: 20
  horizon_s: 0.5
  input_bounds: motor_torque   # eq. 9: the motor torque is the decision variable, its range a box
  slack_l1: 5000.0
  slack_l2: 100.0
  qp_mu0: 300.0
  qp_tol: 1.0e-2
  weights:
    position: [60, 60, 80]
    velocity: [3, 3, 3]
    attitude: [3, 3, 10]
    angular_rate: [1, 1, 1]
    acceleration: [0.05, 0.05, 0.05]
    angular_acceleration: [0.01, 0.01, 0.01]
    input_rate: 1.0e-3
    terminal_scale: 0.5
  c_beta_weight: {low: 2.0, high: 400.0, high_until_fraction: 0.3, low_from_fraction: 0.8}
predictor: {model: constant_acceleration, process_noise: 100.0, lost_after_s: 0.25, preview_s: 0.5}
