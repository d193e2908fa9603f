# Fully actuated hexarotor: six propellers on a 0.25 m radius, each tilted by
# 30 deg about its arm, alternating sides (rank(G) = 6), with a down-looking camera.
# Copy this file and edit it: `pnmpc platform show my_hex.yaml` checks it.
name: hex_tilted
mass: 2.0                       # kg
inertia: [0.04, 0.04, 0.07]     # kg m^2 (diagonal)
gravity: 9.81                   # m/s^2
propeller:                      # shared by every rotor; a rotor may override any key
  thrust_coefficient: 6.5e-6    # c_f, N/(rad/s)^2
  drag_coefficient: 1.1e-7      # c_tau, N m/(rad/s)^2  (kappa = 0.0169 m)
  rotor_inertia: 2.5e-5         # J_r, kg m^2 (rotor + propeller)
  speed_min: 100.0              # rad/s
  speed_max: 1100.0             # rad/s -> 7.9 N per rotor
  torque_min: 0.0               # N m (no active braking)
  torque_max: 0.2               # N m
rotors:                         # axis = Rot(arm, +-30 deg) z_B, spin alternates with the tilt side
  - {position: [ 0.2500,  0.0000, 0.0], axis: [ 0.0000,  0.5000, 0.8660], spin:  1}
  - {position: [ 0.1250,  0.2165, 0.0], axis: [ 0.4330, -0.2500, 0.8660], spin: -1}
  - {position: [-0.1250,  0.2165, 0.0], axis: [-0.4330, -0.2500, 0.8660], spin:  1}
  - {position: [-0.2500,  0.0000, 0.0], axis: [ 0.0000,  0.5000, 0.8660], spin: -1}
  - {position: [-0.1250, -0.2165, 0.0], axis: [ 0.4330, -0.2500, 0.8660], spin:  1}
  - {position: [ 0.1250, -0.2165, 0.0], axis: [-0.4330, -0.2500, 0.8660], spin: -1}
sensor:
  position: [0.0, 0.0, -0.08]   # m, in B
  rotation_rpy_deg: [180, 0, 0] # looks straight down
  fov_half_angle_deg: 40
  intrinsics: {width: 640, height: 480, fx: 286.0, fy: 286.0, cx: 320.0, cy: 240.0}
