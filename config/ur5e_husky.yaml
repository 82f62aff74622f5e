# A UR5e arm on a four-wheeled, unsuspended base (a Clearpath Husky class vehicle) on two road tracks.
# Joint positions are the URDF's (ur5e/ur5e.urdf), in chain order:
#   shoulder_pan, shoulder_lift, elbow, wrist_1, wrist_2, wrist_3.
model: full_car
name: UR5e on a Husky-class base
urdf: ur5e/ur5e.urdf
chain: {root: base_link, tip: tool0}
# Joint stiffness: ASSUMED, not measured on a UR5e. Each joint is a strain-wave (harmonic drive) gear, whose
# catalogued torsional stiffness is of order 1e4 N m/rad for the sizes of the large joints (about 25-32) and a few
# 1e3 N m/rad for the wrist sizes (about 14-17); published identifications of UR arms' joint stiffness are of the
# same order. Damping: structural damping of geared joints is a few per cent of critical; these give each
# joint's dominant mode 3 to 4.5 % at the demo's pose (0, -1.2, 1.6, -1.9, -1.57, 0 rad).
joints:
  shoulder_pan_joint:  {stiffness: 3.0e4, damping: 6.8}
  shoulder_lift_joint: {stiffness: 3.0e4, damping: 7.4}
  elbow_joint:         {stiffness: 1.5e4, damping: 5.2}
  wrist_1_joint:       {stiffness: 4.0e3, damping: 0.37}
  wrist_2_joint:       {stiffness: 4.0e3, damping: 0.25}
  wrist_3_joint:       {stiffness: 4.0e3, damping: 0.06}
body:
  # Husky chassis 46.034 kg (inertial_link of husky_description's husky.urdf.xacro) plus four 2.637 kg wheels
  # (wheel.urdf.xacro): the base has no suspension, so the wheels move with the body on their tyres.
  mass: 56.58
  # the chassis' ixx 0.6022 and iyy 1.7386 kg m^2 (same file) plus the wheels at (+-0.256, +-0.2854) m
  inertia: {roll: 1.461, pitch: 2.430}
  # the arm's base on the top plate, ahead of the centre (husky's UR5 mount: 0.3058 m ahead of the top plate
  # origin); heights from the same file: top plate about 0.245 m over base_link, the CG 0.062 m over it
  mount: {xyz: [0.31, 0.0, 0.19], rpy: [0.0, 0.0, 0.0]}
# corners at the wheel positions: wheelbase 0.512 m, track 0.5708 m (husky.urdf.xacro), CG taken at the centre.
# Tyre vertical stiffness ASSUMED 6e4 N/m (a 0.33 m pneumatic tyre at low pressure), damping about 10 % of
# critical for a quarter of the loaded robot (about 19 kg): 2 * 0.1 * sqrt(6e4 * 19) = 210 N s/m.
suspensions:
  - {x: 0.256, y: 0.2854, stiffness: 6.0e4, damping: 210.0}
  - {x: 0.256, y: -0.2854, stiffness: 6.0e4, damping: 210.0}
  - {x: -0.256, y: 0.2854, stiffness: 6.0e4, damping: 210.0}
  - {x: -0.256, y: -0.2854, stiffness: 6.0e4, damping: 210.0}
# an ISO 8608 class B road (good asphalt to smooth gravel), exponential fit with a 100 m cutoff; the left and
# right tracks half correlated
road: {type: iso8608, class: B, cutoff_wavelength: 100.0, track_correlation: 0.5}
limits: {max_speed: 1.0, max_accel: 3.0}   # Husky A200: 1.0 m/s top speed
