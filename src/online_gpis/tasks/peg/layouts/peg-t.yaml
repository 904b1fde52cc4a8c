# Peg-T: a T; the hole is in the pocket left of the stem under the bar (docs/peg_task.md, "Layouts").
# Boxes: centre [x, y, z] (m), size [sx, sy, sz] full extents (m), yaw (rad).
name: peg-t
hole: [-0.04, 0.125]
start: [0.15, 0.07]
boxes:
  - name: top bar           # x -0.24..0.24, y 0.155..0.185
    centre: [0.0, 0.17, 0.025]
    size: [0.48, 0.03, 0.018]
    yaw: 0.0
  - name: stem              # x -0.015..0.015, y -0.015..0.165
    centre: [0.0, 0.075, 0.025]
    size: [0.03, 0.18, 0.018]
    yaw: 0.0
