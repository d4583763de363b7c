# Schunk LWA-4P, the detection set-up of the paper (sec. IV-B), in iacli's acceleration-free
# momentum form (docs/method.md): the same robot and box as configs/lwa4p_detect_paper.yaml
# (the paper's per-sample form, eq. 20), with a velocity error instead of an acceleration one.
# static (Coulomb) friction 70-130 % of nominal; link 6 mass and inertia 100-200 % of
# nominal; link 6 COM -4.2..+4.2 cm around the nominal COM (each axis). Other links nominal.
# Numbers: ../shared/reference/lwa4p-facts.md sec. 3 (2017 papers' module database).
# Not given by the paper, chosen here and marked as such: the zero-velocity band and the
# extra Coulomb term of eq. (21), the disturbance [d] and the velocity error.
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
  coulomb:                                                              # N·m, 70-130 %
    arm_1_joint: [5.565, 10.335]
    arm_2_joint: [5.39, 10.01]
    arm_3_joint: [5.215, 9.685]
    arm_4_joint: [4.207, 7.813]
    arm_5_joint: [1.365, 2.535]
    arm_6_joint: [2.31, 4.29]
  coulomb_extra: {all: [-0.5, 0.5]}          # N·m      (iacli's choice)
  zero_velocity_band: {all: [-0.01, 0.01]}   # rad/s    (iacli's choice)

disturbance: {all: [-1.0, 1.0]}              # N·m      (iacli's choice)
velocity_error: {all: 2.1e-4}                # rad/s: the simulated noise (2e-4) + the written logs' rounding

uncertainty:
  links:
    arm_6_link:
      mass: {scale: [1.0, 2.0]}                                  # 1.5-3.0 kg
      com: {x: [-0.042, 0.042], y: [-0.042, 0.042], z: [-0.042, 0.042]}   # m
      inertia: {scale: [1.0, 2.0]}

detection:
  form: momentum                               # acceleration-free (the default with velocities)
  effort_timing: held                          # the simulator logs the command held over a period
  signal: current                              # the LWA-4P logs motor currents (A)
  filter: {type: lowpass, order: 1, cutoff_hz: 10}
  merge_gap: 0.05                              # s
