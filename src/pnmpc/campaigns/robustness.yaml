# How fast can the marker go before it is lost, with and without the field-of-view
# constraint, and how does model mismatch move that speed?  The Fig. 5 scenario
# (increasing-speed: the marker's speed ramps up to its peak over the whole run)
# over the marker's peak speed, with and without perception; the plant's mass and
# inertia off the controller's model by up to +-20 % and the camera latency
# between 0 and 30 ms, drawn at random (seeded); 5 seeds.  7 x 2 x 6 x 5 = 420 runs.
#
#   pnmpc campaign robustness --out runs/robustness
#   pnmpc campaign report runs/robustness
name: robustness
description: "Fig. 5 over the marker's peak speed (1-4 m/s), +-20 % mass/inertia mismatch, 0-30 ms latency, 5 seeds, with and without perception"
scenario: increasing-speed
grid:
  features.0.speed_end_mps: [1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0]
  controller.perception: [true, false]
random:
  samples: 6
  seed: 0
  ranges:
    perturbations.mass: [-0.2, 0.2]
    perturbations.inertia: [-0.2, 0.2]
    camera.latency_s: [0.0, 0.03]
seeds: [0, 1, 2, 3, 4]
