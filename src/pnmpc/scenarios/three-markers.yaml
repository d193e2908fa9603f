# Several features at once: three markers start close together under the
# quadrotor, move apart and come back, again and again, while the group drifts
# 0.5 m along x and back; the reference follows their centroid 1.5 m above it.
#
# Geometry.  The markers leave from 0.15 m around the origin in the directions
# 90, 210 and 330 deg and go out to 1.6 m around (0.5, 0, 0) in the same
# directions (back_and_forth, so they slow down at both ends).  Their speeds
# are proportional to their segment lengths (1.534, 1.047 and 1.900 m), which
# keeps the three in phase: all three are 1.6 m from (0.5, 0, 0) at the same
# moment, once per cycle, and the centroid moves from (0, 0, 0) to (0.5, 0, 0)
# and back in step with the spread.  The cycle lasts 8 s at the start (peak
# marker speeds 0.60, 0.41, 0.75 m/s; the first full spread at t = 3.8 s) and
# 5 s at the end of the 20 s ramp (0.96, 0.66, 1.19 m/s).
#
# At the reference's height (1.5 m, camera at 1.45 m) the 40 deg half-angle
# cone covers 1.45 tan(40 deg) = 1.22 m around the point below, less than the
# 1.6 m spread: to keep all three in view the vehicle has to climb to at least
# 1.6 / tan(40 deg) + 0.05 = 1.96 m above the centroid (seed 0: 2.40, 2.36 and
# 2.50 m at the three spreads, t = 3.8, 10.4 and 16.1 s) and come down again as they
# close, at up to 0.63 m/s, with the motor torques reaching both ends of their
# range.  While they are spread the vehicle can hardly tilt (the markers lie on
# all sides of the cone), so it cannot brake horizontally either.  With a
# 1.8 m spread, a drift of the group of 1 m or even 0.4 m (both tried) traps it
# moving away from a marker at the border, and it diverges.
#
# The height weight is 20, not increasing-speed's 80: the climb the spread
# needs is 0.5-0.8 m above the 1.5 m reference, and a stiff height weight held
# the vehicle down at the cone's border, where keeping a marker in view means
# tilting towards it, which accelerates the vehicle away from it.  With 80 the
# run was lost in 3 of 10 seeds on an AVX-512 CPU (the vehicle ran away from
# about 4 s and fell; 20 December 2026); with 20 all of 20 seeds, and 8 of 8
# with that CPU's AVX-512 paths off, kept the three in view (min c_beta after
# 0.5 s >= 0.740, at most 0.12 s out of view per marker, 0.08 s in 27 of the 28
# runs), the highest point of a run at 2.4-2.6 m.  Tried on 10 seeds each and not taken: tilt limits of 0.5
# and 0.7 rad (5 and 9 runs fell), HPIPM's balance mode (2 lost), slack_l1 1000
# (all complete, but up to 9.5 s out of view).
#
# `pnmpc simulate three-markers --no-perception` is the ablation: it tracks the
# 1.5 m reference and loses all three markers (each 6-8 s out of view).
#
# Values pinned (the controller is increasing-speed's but for the height weight, with flight's 1 s
# horizon and 1 s preview: the markers' motion is smooth and well predicted).
name: three-markers
description: "Three markers spread from under quad_x to 1.6 m and back (cycle 8 -> 5 s); follow their centroid 1.5 m above"
platform: quad_x
duration_s: 20.0
control_rate_hz: 200
camera: {rate_hz: 60, latency_s: 0.0, pixel_noise: 0.5, tag_size_m: 0.2}
features:
  - {motion: back_and_forth, start: [0.0, 0.15, 0.0], end: [0.5, 1.6, 0.0], speed_start_mps: 0.6023, speed_end_mps: 0.9637, ramp_time_s: 20.0}
  - {motion: back_and_forth, start: [-0.1299, -0.075, 0.0], end: [-0.8856, -0.8, 0.0], speed_start_mps: 0.4113, speed_end_mps: 0.6580, ramp_time_s: 20.0}
  - {motion: back_and_forth, start: [0.1299, -0.075, 0.0], end: [1.8856, -0.8, 0.0], speed_start_mps: 0.7459, speed_end_mps: 1.1935, ramp_time_s: 20.0}
reference: {type: follow_centroid, offset: [0, 0, 1.5], yaw: 0.0}
controller:
  horizon_steps: 20
  horizon_s: 1.0
  input_bounds: motor_torque   # eq. 9: the motor torque is the decision variable, its range a box
  slack_l1: 5000.0
  slack_l2: 100.0
  weights:
    position: [60, 60, 20]   # height 20: see the comment above
    velocity: [3, 3, 3]
    attitude: [3, 3, 10]
    angular_rate: [1, 1, 1]
    acceleration: [0.05, 0.05, 0.05]
    angular_acceleration: [0.01, 0.01, 0.01]
    input_rate: 1.0e-3
    terminal_scale: 0.5
  c_beta_weight: {low: 2.0, high: 400.0, high_until_fraction: 0.3, low_from_fraction: 0.8}
predictor: {model: constant_acceleration, process_noise: 100.0, lost_after_s: 0.25, preview_s: 1.0}
