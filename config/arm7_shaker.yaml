# A Franka-class 7-joint arm (arm7/arm7.urdf) bolted to a shaker table: the nominal model of an identification
# campaign. Joint positions are the URDF's, joint1 (base) to joint7 (flange).
model: nonwheeled
name: 7-joint arm on a shaker (nominal)
urdf: arm7/arm7.urdf
chain: {root: arm7_link0, tip: arm7_tcp}
# Joint stiffness and damping: ASSUMED (the order of published values for strain-wave geared arms of this size);
# a campaign identifies them (mobman-identify).
joints:
  arm7_joint1: {stiffness: 1.2e4, damping: 6.0}
  arm7_joint2: {stiffness: 1.2e4, damping: 6.0}
  arm7_joint3: {stiffness: 8.0e3, damping: 3.0}
  arm7_joint4: {stiffness: 8.0e3, damping: 3.0}
  arm7_joint5: {stiffness: 3.0e3, damping: 0.6}
  arm7_joint6: {stiffness: 3.0e3, damping: 0.6}
  arm7_joint7: {stiffness: 2.0e3, damping: 0.2}
base_excitation:
  intensity: {x: 0.2, y: 0.2, z: 1.0}
