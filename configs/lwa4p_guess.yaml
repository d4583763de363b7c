# Schunk LWA-4P with a hand-set, deliberately loose box: what a user writes before
# calibrating (docs/calibrate.md). Nominal values as configs/lwa4p_detect.yaml; the guesses:
# link 6 (tool side) mass and inertia 60-250 % of the URDF, its COM anywhere within +-6 cm,
# Coulomb friction over a wide range, a disturbance of +-3 N·m on every joint.
# `iacli calibrate configs/lwa4p_guess.yaml LOG... --out calibrated.yaml` tightens it.
robot:
  urdf: ../samples/lwa4p/lwa4p.urdf

limits:
  current: {all: [-8, 8], arm_5_joint: [-2, 2], arm_6_joint: [-2, 2]}   # A

motors:
  torque_per_amp: {all: 6.864, arm_5_joint: 10.0, arm_6_joint: 10.0}    # N·m/A
  rotor_inertia: {all: 0.691, arm_5_joint: 0.210, arm_6_joint: 0.210}   # kg·m^2

friction:
  viscous:                                                              # N·m·s/rad
    arm_1_joint: 14.79
    arm_2_joint: 15.70
    arm_3_joint: 18.44
    arm_4_joint: 16.64
    arm_5_joint: 4.09
    arm_6_joint: 2.96
  coulomb:                                                              # N·m, guessed
    arm_1_joint: [4, 12]
    arm_2_joint: [4, 12]
    arm_3_joint: [4, 12]
    arm_4_joint: [3, 9]
    arm_5_joint: [1, 3]
    arm_6_joint: [1.5, 5]
  coulomb_extra: {all: [-0.5, 0.5]}          # N·m
  zero_velocity_band: {all: [-0.01, 0.01]}   # rad/s

disturbance: {all: [-3.0, 3.0]}              # N·m, guessed
acceleration_error: {all: [-0.2, 0.2]}       # rad/s^2: the per-sample rows of level 2
velocity_error: {all: 2.1e-4}                # rad/s: noise 2e-4 + rounding; the momentum form (default)

uncertainty:
  links:
    arm_6_link:
      mass: {scale: [0.6, 2.5]}                                    # 0.9-3.75 kg
      com: {x: [-0.06, 0.06], y: [-0.06, 0.06], z: [-0.06, 0.06]}  # m
      inertia: {scale: [0.6, 2.5]}

detection:
  signal: current
  filter: {type: lowpass, order: 1, cutoff_hz: 10}
  merge_gap: 0.05
