# Thesis two-link arm on a massive base (ship deck, building), chapter 4:
# uniform 1 m rods (I = m l^2 / 12, centroid at mid-length), equal joints.
# The base (mount point) is shaken by white vertical acceleration.
model: nonwheeled
name: thesis two-link, non-wheeled
links:
  - {name: shoulder, length: 1.0, mass: 5.0, com: 0.5, inertia: 0.416667, stiffness: 4000.0, damping: 8.0}
  - {name: elbow,    length: 1.0, mass: 5.0, com: 0.5, inertia: 0.416667, stiffness: 4000.0, damping: 8.0}
base_excitation:
  intensity: {x: 0.0, z: 1.0, pitch: 0.0}   # q in E[a(t) a(t')] = q delta, (m/s^2)^2 s
  # modulation: {W: 15.0, a1: 0.1, a2: 0.5}  # optional nonstationary envelope, 1/s
