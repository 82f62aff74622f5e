# Thesis table 10.1, nominal values: the two-link arm of the identification example (chapter 10)
# on a shaken base. Light joint damping (the thesis neglects it; without any, settling never ends).
model: nonwheeled
name: thesis identification arm (nominal)
links:
  - {name: j1, length: 1.0, mass: 5.6, com: 0.35, inertia: 2.5, stiffness: 4596.0, damping: 2.0}
  - {name: j2, length: 1.0, mass: 3.5, com: 0.45, inertia: 1.9, stiffness: 3215.0, damping: 2.0}
base_excitation:
  intensity: {z: 1.0}
