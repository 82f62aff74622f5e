# A UR5e bolted to a shaker table: the nominal model of an identification campaign (mobman-identify). Joint
# positions are the URDF's (ur5e/ur5e.urdf), in chain order: shoulder_pan, shoulder_lift, elbow, wrist_1, wrist_2,
# wrist_3. The URDF's masses and inertias are taken as known; the joints' stiffness and damping are the guesses of
# ur5e_husky.yaml (ASSUMED, not measured), which a campaign identifies.
model: nonwheeled
name: UR5e on a shaker (nominal)
urdf: ur5e/ur5e.urdf
chain: {root: base_link, tip: tool0}
joints:
  shoulder_pan_joint:  {stiffness: 3.0e4, damping: 6.8}
  shoulder_lift_joint: {stiffness: 3.0e4, damping: 7.4}
  elbow_joint:         {stiffness: 1.5e4, damping: 5.2}
  wrist_1_joint:       {stiffness: 4.0e3, damping: 0.37}
  wrist_2_joint:       {stiffness: 4.0e3, damping: 0.25}
  wrist_3_joint:       {stiffness: 4.0e3, damping: 0.06}
base_excitation:
  intensity: {x: 0.2, y: 0.2, z: 1.0}
