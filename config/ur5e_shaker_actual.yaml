# The "actual" UR5e of the sample shaker campaign (scripts/make_sample_bags.sh): ur5e_shaker_nominal.yaml with
# each joint's stiffness and damping changed by a few per cent. Joint
# positions are the URDF's (ur5e/ur5e.urdf), in chain order: shoulder_pan, shoulder_lift, elbow, wrist_1, wrist_2,
# wrist_3. The deviations from the nominal (stiffness, damping) in per cent: pan +7, -10; lift -5, +10; elbow +10, +5;
# wrist_1 -8, -10; wrist_2 +4, +10; wrist_3 -6, 0.
model: nonwheeled
name: UR5e on a shaker (actual)
urdf: ur5e/ur5e.urdf
chain: {root: base_link, tip: tool0}
joints:
  shoulder_pan_joint:  {stiffness: 3.21e+04, damping: 6.12}
  shoulder_lift_joint: {stiffness: 2.85e+04, damping: 8.14}
  elbow_joint:         {stiffness: 1.65e+04, damping: 5.46}
  wrist_1_joint:       {stiffness: 3680, damping: 0.333}
  wrist_2_joint:       {stiffness: 4160, damping: 0.275}
  wrist_3_joint:       {stiffness: 3760, damping: 0.06}
base_excitation:
  intensity: {x: 0.2, y: 0.2, z: 1.0}
