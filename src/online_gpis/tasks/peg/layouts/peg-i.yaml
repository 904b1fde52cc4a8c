# Peg-I: one straight bar between the start and the hole (docs/peg_task.md, "Layouts").
# Boxes: centre [x, y, z] (m), size [sx, sy, sz] full extents (m), yaw (rad).
name: peg-i
hole: [0.0, 0.20]
start: [0.0, -0.05]
boxes:
  - name: bar               # x -0.26..0.26, y 0.155..0.185
    centre: [0.0, 0.17, 0.025]
    size: [0.52, 0.03, 0.018]
    yaw: 0.0
