# Two-link arm on a half car (thesis chapter 8) on an ISO 8608 class C road.
model: half_car
name: two-link on a half car
links:
  - {name: shoulder, length: 1.0, mass: 5.0, com: 0.5, inertia: 0.416667, stiffness: 4000.0, damping: 8.0}
  - {name: elbow,    length: 1.0, mass: 5.0, com: 0.5, inertia: 0.416667, stiffness: 3000.0, damping: 6.0}
body:
  mass: 40.0            # kg
  pitch_inertia: 10.0   # kg m^2 about the CG
  mount: [0.2, 0.3]     # m, first joint from the body CG
suspensions:            # front first; x from the CG, m
  - {stiffness: 8000.0, damping: 300.0, x: 0.6}
  - {stiffness: 9000.0, damping: 350.0, x: -0.7}
road:
  type: iso8608
  class: C
  cutoff_wavelength: 100.0   # m; the exponential model's alpha = 2 pi / cutoff
