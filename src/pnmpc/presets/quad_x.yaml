# X-configuration quadrotor, 1 kg class, with a down-looking camera.
# Copy this file and edit it: `pnmpc platform show my_quad.yaml` checks it.
name: quad_x
mass: 1.0                       # kg
inertia: [0.0082, 0.0082, 0.0149]   # kg m^2 (diagonal)
gravity: 9.81                   # m/s^2
propeller:                      # shared by every rotor; a rotor may override any key
  thrust_coefficient: 6.5e-6    # c_f, N/(rad/s)^2
  drag_coefficient: 1.1e-7      # c_tau, N m/(rad/s)^2  (kappa = 0.0169 m)
  rotor_inertia: 1.5e-5         # J_r, kg m^2 (rotor + propeller)
  speed_min: 100.0              # rad/s
  speed_max: 1100.0             # rad/s -> 7.9 N per rotor, thrust-to-weight 3.2
  torque_min: 0.0               # N m (no active braking)
  torque_max: 0.2               # N m
rotors:                         # arm 0.17 m, front-left / rear-left / rear-right / front-right
  - {position: [ 0.120,  0.120, 0.0], axis: [0, 0, 1], spin:  1}
  - {position: [-0.120,  0.120, 0.0], axis: [0, 0, 1], spin: -1}
  - {position: [-0.120, -0.120, 0.0], axis: [0, 0, 1], spin:  1}
  - {position: [ 0.120, -0.120, 0.0], axis: [0, 0, 1], spin: -1}
sensor:
  position: [0.0, 0.0, -0.05]   # m, in B
  rotation_rpy_deg: [180, 0, 0] # looks straight down
  fov_half_angle_deg: 40
  intrinsics: {width: 640, height: 480, fx: 286.0, fy: 286.0, cx: 320.0, cy: 240.0}
