# Schunk LWA-4P, the scaling set-up of the paper (sec. IV-A):
# link 6 mass 1.5-3.0 kg, its COM shifted 0-4.2 cm along the flange axis (z of arm_6_link),
# its inertia about the COM 100-200 % of nominal; every other link nominal.
# Current limits 8 A (joints 1-4) and 2 A (joints 5-6).
# Motor, rotor and friction numbers: ../shared/reference/lwa4p-facts.md sec. 3 (the 2017
# papers' module database, AndreaGiusti/OTFCtrlModRob Papers/modulesDB), joint side.
robot:
  urdf: ../samples/lwa4p/lwa4p.urdf
  gravity: [0, 0, -9.81]

limits:
  current: {all: [-8, 8], arm_5_joint: [-2, 2], arm_6_joint: [-2, 2]}   # A

motors:
  torque_per_amp: {all: 6.864, arm_5_joint: 10.0, arm_6_joint: 10.0}    # N·m/A, k_tau * k_r
  rotor_inertia: {all: 0.691, arm_5_joint: 0.210, arm_6_joint: 0.210}   # kg·m^2, K_r^2 I_m

friction:
  viscous:                                                              # N·m·s/rad
    arm_1_joint: 14.79
    arm_2_joint: 15.70
    arm_3_joint: 18.44
    arm_4_joint: 16.64
    arm_5_joint: 4.09
    arm_6_joint: 2.96
  coulomb:                                                              # N·m
    arm_1_joint: 7.95
    arm_2_joint: 7.70
    arm_3_joint: 7.45
    arm_4_joint: 6.01
    arm_5_joint: 1.95
    arm_6_joint: 3.30

uncertainty:
  links:
    arm_6_link:
      mass: [1.5, 3.0]              # kg (URDF: 1.5 kg, link + gripper)
      com: {z: [0.0, 0.042]}        # m, offset from the URDF COM along the flange axis
      inertia: {scale: [1.0, 2.0]}  # x URDF inertia about the COM

# The paper's scaling trajectory (sec. IV-A): rest-to-rest quintic, dt = 5 s (the paper's
# "t_f = 4 s" is a typo: its factors fit 5 s, 5 / 2.15 = 2.33 s and 5 / 1.53 = 3.27 s).
trajectory:
  type: quintic
  q0: [0.7853981633974483, -0.7853981633974483, 0.0, -0.7853981633974483, 1.5707963267948966, -0.7853981633974483]
  qf: [-0.7853981633974483, 0.7853981633974483, 0.0, 0.7853981633974483, -1.5707963267948966, -2.356194490192345]
  duration: 5.0
  samples: 1001
