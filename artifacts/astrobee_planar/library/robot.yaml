# Planar abstraction of NASA's Astrobee free-flyer on a granite air-bearing table
# (x forward, y to port, z up; only nozzles whose thrust lies in the x-y plane).
# Astrobee carries two propulsion modules, one on each side (port/starboard); each
# module blows through nozzles on its forward and aft faces and on its outer side
# face. Here: per module two forward-blowing and two aft-blowing nozzles at two
# lateral offsets, and two side nozzles, 12 in all, each nozzle max ~0.6 N.
# Mass and inertia are Astrobee's order of magnitude (about 10 kg, Izz ~ 0.15 kg m^2);
# positions are rounded. The layout is mirror-symmetric about both body axes but not
# 4-fold symmetric, so its symmetry group (order 4) differs from the KTH robot's (8).
name: astrobee_planar
mass: 9.58          # kg
inertia: 0.153      # kg m^2
thrusters:
  # port module (y > 0)
  - {name: P_AFT_IN,  position: [-0.15, 0.06], direction: [1.0, 0.0], f_max: 0.6}
  - {name: P_AFT_OUT, position: [-0.15, 0.11], direction: [1.0, 0.0], f_max: 0.6}
  - {name: P_FWD_IN,  position: [0.15, 0.06], direction: [-1.0, 0.0], f_max: 0.6}
  - {name: P_FWD_OUT, position: [0.15, 0.11], direction: [-1.0, 0.0], f_max: 0.6}
  - {name: P_SIDE_F,  position: [0.04, 0.16], direction: [0.0, -1.0], f_max: 0.6}
  - {name: P_SIDE_A,  position: [-0.04, 0.16], direction: [0.0, -1.0], f_max: 0.6}
  # starboard module (y < 0), mirror image
  - {name: S_AFT_IN,  position: [-0.15, -0.06], direction: [1.0, 0.0], f_max: 0.6}
  - {name: S_AFT_OUT, position: [-0.15, -0.11], direction: [1.0, 0.0], f_max: 0.6}
  - {name: S_FWD_IN,  position: [0.15, -0.06], direction: [-1.0, 0.0], f_max: 0.6}
  - {name: S_FWD_OUT, position: [0.15, -0.11], direction: [-1.0, 0.0], f_max: 0.6}
  - {name: S_SIDE_F,  position: [0.04, -0.16], direction: [0.0, 1.0], f_max: 0.6}
  - {name: S_SIDE_A,  position: [-0.04, -0.16], direction: [0.0, 1.0], f_max: 0.6}
