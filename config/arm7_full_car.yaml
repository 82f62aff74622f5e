# A Franka-class 7-joint arm (arm7/arm7.urdf) on a four-wheeled, unsuspended base of the Husky's class: the
# benchmarks' 7-joint full car (24 states). Joint positions are the URDF's, joint1 (base) to joint7 (flange).
model: full_car
name: 7-joint arm on a four-wheeled base
urdf: arm7/arm7.urdf
chain: {root: arm7_link0, tip: arm7_tcp}
# Joint stiffness and damping: ASSUMED, as in arm7_shaker.yaml.
joints:
  arm7_joint1: {stiffness: 1.2e4, damping: 6.0}
  arm7_joint2: {stiffness: 1.2e4, damping: 6.0}
  arm7_joint3: {stiffness: 8.0e3, damping: 3.0}
  arm7_joint4: {stiffness: 8.0e3, damping: 3.0}
  arm7_joint5: {stiffness: 3.0e3, damping: 0.6}
  arm7_joint6: {stiffness: 3.0e3, damping: 0.6}
  arm7_joint7: {stiffness: 2.0e3, damping: 0.2}
# body, corners, road and limits as ur5e_husky.yaml's (a Husky-class base; tyres ASSUMED, argued there)
body:
  mass: 56.58
  inertia: {roll: 1.461, pitch: 2.430}
  mount: {xyz: [0.31, 0.0, 0.19], rpy: [0.0, 0.0, 0.0]}
suspensions:
  - {x: 0.256, y: 0.2854, stiffness: 6.0e4, damping: 210.0}
  - {x: 0.256, y: -0.2854, stiffness: 6.0e4, damping: 210.0}
  - {x: -0.256, y: 0.2854, stiffness: 6.0e4, damping: 210.0}
  - {x: -0.256, y: -0.2854, stiffness: 6.0e4, damping: 210.0}
road: {type: iso8608, class: B, cutoff_wavelength: 100.0, track_correlation: 0.5}
limits: {max_speed: 1.0, max_accel: 3.0}
