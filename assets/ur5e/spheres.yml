# Collision spheres for ur5e.urdf, fitted to its <collision> geometry by
# `avoid robot spheres --max-error 0.03` (src/robot/fit_spheres.rs): the spheres cover
# every shape's surface and reach at most max_error beyond it.
# 67 spheres; measured max protrusion 0.03000 m (bound 0.03000 m).
# max_error: 0.03 m
collision_spheres:
  base_link:
    - center: [0.013636, -0.027273, 0.045]
      radius: 0.074507
    - center: [-0.013636, 0.027273, 0.045]
      radius: 0.074507
    - center: [-0.027273, -0.013636, 0.045]
      radius: 0.074507
    - center: [0.027273, 0.013636, 0.045]
      radius: 0.074507
    - center: [-0.027273, 0.013636, 0.045]
      radius: 0.074507
    - center: [-0.013636, -0.027273, 0.045]
      radius: 0.074507
    - center: [0.013636, 0.027273, 0.045]
      radius: 0.074507
    - center: [0.027273, -0.013636, 0.045]
      radius: 0.074507
    - center: [-0.085, 0, 0.03]
      radius: 0.044998
  shoulder_link:
    - center: [0, 0, 0.12075]
      radius: 0.089998
    - center: [0, 0, 0.13425]
      radius: 0.089998
    - center: [0.013333, 0, 0.10725]
      radius: 0.076665
    - center: [0.013333, 0, 0.14775]
      radius: 0.076665
    - center: [0, -0.04, 0.08025]
      radius: 0.049998
    - center: [0, -0.04, 0.17475]
      radius: 0.049998
    - center: [0, 0.013333, 0.10725]
      radius: 0.076665
    - center: [0, 0.013333, 0.14775]
      radius: 0.076665
    - center: [-0.053333, -0.026667, 0.06675]
      radius: 0.03037
    - center: [-0.053333, -0.026667, 0.18825]
      radius: 0.03037
    - center: [-0.053333, 0.026667, 0.06675]
      radius: 0.03037
    - center: [-0.053333, 0.026667, 0.18825]
      radius: 0.03037
    - center: [0.013333, -0.04, 0.08025]
      radius: 0.047835
    - center: [0.013333, -0.04, 0.17475]
      radius: 0.047835
    - center: [0.013333, 0.013333, 0.09375]
      radius: 0.063748
    - center: [0.013333, 0.013333, 0.14775]
      radius: 0.071142
  upper_arm_link:
    - center: [0, 0, 0.078182]
      radius: 0.08818
    - center: [0, 0, 0.121818]
      radius: 0.08818
    - center: [-0.026667, -0.026667, 0.041818]
      radius: 0.051817
    - center: [-0.026667, -0.026667, 0.158182]
      radius: 0.051817
    - center: [-0.026667, 0.026667, 0.041818]
      radius: 0.051817
    - center: [-0.026667, 0.026667, 0.158182]
      radius: 0.051817
    - center: [0.013333, -0.013333, 0.056364]
      radius: 0.066362
    - center: [0.013333, -0.013333, 0.143636]
      radius: 0.066362
    - center: [0.013333, 0.013333, 0.056364]
      radius: 0.066362
    - center: [0.013333, 0.013333, 0.143636]
      radius: 0.066362
    - center: [-0.318833, 0, 0.12]
      radius: 0.084998
    - center: [-0.106167, 0, 0.12]
      radius: 0.084998
    - center: [-0.216167, 0, 0.12]
      radius: 0.084998
    - center: [-0.326167, 0, 0.12]
      radius: 0.081332
    - center: [-0.098833, 0, 0.12]
      radius: 0.081332
    - center: [-0.370326, -0.034375, 0.154375]
      radius: 0.036385
    - center: [-0.054674, -0.034375, 0.154375]
      radius: 0.036385
    - center: [-0.370326, 0.034375, 0.154375]
      radius: 0.036385
    - center: [-0.054674, 0.034375, 0.154375]
      radius: 0.036385
    - center: [-0.34163, -0.006875, 0.113125]
      radius: 0.065868
    - center: [-0.08337, -0.006875, 0.113125]
      radius: 0.065868
    - center: [-0.34163, 0.006875, 0.113125]
      radius: 0.065868
    - center: [-0.08337, 0.006875, 0.113125]
      radius: 0.065868
    - center: [-0.425, 0, 0.038462]
      radius: 0.084998
    - center: [-0.425, 0, 0.118846]
      radius: 0.081152
    - center: [-0.431875, -0.006875, 0.016538]
      radius: 0.066537
    - center: [-0.418125, 0.006875, 0.016538]
      radius: 0.066537
    - center: [-0.459375, -0.034375, 0.162692]
      radius: 0.036385
    - center: [-0.459375, 0.034375, -0.012692]
      radius: 0.036385
    - center: [-0.459375, 0.034375, 0.162692]
      radius: 0.036385
    - center: [-0.418125, -0.006875, 0.016538]
      radius: 0.066537
    - center: [-0.418125, -0.006875, 0.133462]
      radius: 0.066537
    - center: [-0.418125, 0.006875, 0.133462]
      radius: 0.066537
  forearm_link:
    - center: [-0.2961, 0, 0]
      radius: 0.074998
    - center: [-0.0961, 0, 0]
      radius: 0.074998
    - center: [-0.1961, 0, 0]
      radius: 0.074998
  wrist_1_link:
    - center: [0, 0, 0.050909]
      radius: 0.074998
    - center: [0, 0, 0.123636]
      radius: 0.066362
    - center: [0, 0, 0.036364]
      radius: 0.066362
  wrist_2_link:
    - center: [0, 0, 0.048125]
      radius: 0.074998
    - center: [0, 0, 0.061875]
      radius: 0.074998
  wrist_3_link:
    - center: [0, 0, 0.0646]
      radius: 0.064998
