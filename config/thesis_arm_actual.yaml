# Thesis table 10.1, "actual" values: the robot a simulated campaign is recorded on.
model: nonwheeled
name: thesis identification arm (actual)
links:
  - {name: j1, length: 1.0, mass: 6.0, com: 0.45, inertia: 2.7, stiffness: 4656.0, damping: 2.2}
  - {name: j2, length: 1.0, mass: 3.9, com: 0.35, inertia: 2.2, stiffness: 3325.0, damping: 1.8}
base_excitation:
  intensity: {z: 1.0}
