# Two-link arm on a quarter car (thesis chapter 6), exponential road of the
# thesis (alpha = 0.45 1/m) with 1 cm standard deviation.
model: quarter_car
name: two-link on a quarter car
links:
  - {name: shoulder, length: 1.0, mass: 5.0, com: 0.5, inertia: 0.416667, stiffness: 4000.0, damping: 8.0}
  - {name: elbow,    length: 1.0, mass: 5.0, com: 0.5, inertia: 0.416667, stiffness: 3000.0, damping: 6.0}
body:
  mass: 40.0            # kg
  mount: [0.0, 0.25]    # m, first joint from the body CG (x forward, z up)
suspensions:
  - {stiffness: 8000.0, damping: 300.0}
road:
  type: exponential     # R(dx) = variance exp(-alpha |dx|)
  variance: 1.0e-4      # m^2
  alpha: 0.45           # 1/m
