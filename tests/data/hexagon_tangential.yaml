# Regular hexagon robot (test layout, not shipped): one thruster at each vertex, radius 0.2 m,
# blowing tangentially, alternating counter-clockwise (H0, H2, H4) and clockwise (H1, H3, H5).
# No two thrusters share a line of action: there are no opposing pairs, so the allocator is the
# QP (A.1); with stuck thrusters the free ones at the QP optimum can span fewer than 3 dimensions.
name: hexagon_tangential
mass: 8.0          # kg
inertia: 0.16       # kg m^2
thrusters:
  - {name: H0, position: [0.2, 0.0], direction: [0.0, 1.0], f_max: 0.5}
  - {name: H1, position: [0.1, 0.173205080757], direction: [0.866025403784439, -0.5], f_max: 0.5}
  - {name: H2, position: [-0.1, 0.173205080757], direction: [-0.866025403784439, -0.5], f_max: 0.5}
  - {name: H3, position: [-0.2, 0.0], direction: [0.0, 1.0], f_max: 0.5}
  - {name: H4, position: [-0.1, -0.173205080757], direction: [0.866025403784438, -0.5], f_max: 0.5}
  - {name: H5, position: [0.1, -0.173205080757], direction: [-0.866025403784439, -0.5], f_max: 0.5}
normalise_directions: true
