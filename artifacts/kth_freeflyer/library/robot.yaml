# KTH Space Robotics Lab freeflyer (thesis Sec. 3.1, Fig. 3.3-3.4, Appendix B).
# Eight thrusters in four opposing pairs (i,1)/(i,2) on a common line of action at
# lever d = 0.14 m from the centre of mass. Column order = eq. (3.4).
name: kth_freeflyer
mass: 14.5          # kg
inertia: 0.370      # kg m^2
thrusters:
  - {name: F11, position: [0.0, -0.14], direction: [1.0, 0.0], f_max: 1.75}
  - {name: F12, position: [0.0, -0.14], direction: [-1.0, 0.0], f_max: 1.75}
  - {name: F21, position: [0.0, 0.14], direction: [1.0, 0.0], f_max: 1.75}
  - {name: F22, position: [0.0, 0.14], direction: [-1.0, 0.0], f_max: 1.75}
  - {name: F31, position: [0.14, 0.0], direction: [0.0, 1.0], f_max: 1.75}
  - {name: F32, position: [0.14, 0.0], direction: [0.0, -1.0], f_max: 1.75}
  - {name: F41, position: [-0.14, 0.0], direction: [0.0, 1.0], f_max: 1.75}
  - {name: F42, position: [-0.14, 0.0], direction: [0.0, -1.0], f_max: 1.75}
