# Peg-U: a cup around the hole, opening away from the start (docs/peg_task.md, "Layouts").
# Boxes: centre [x, y, z] (m), size [sx, sy, sz] full extents (m), yaw (rad).
name: peg-u
hole: [0.0, 0.20]
start: [0.0, -0.05]
boxes:
  - name: bottom bar        # x -0.0525..0.0525, y 0.1425..0.1775
    centre: [0.0, 0.16, 0.025]
    size: [0.105, 0.035, 0.021]
    yaw: 0.0
  - name: left arm          # x -0.052..-0.022, y 0.165..0.255
    centre: [-0.037, 0.21, 0.025]
    size: [0.03, 0.09, 0.018]
    yaw: 0.0
  - name: right arm         # x 0.022..0.052, y 0.165..0.255
    centre: [0.037, 0.21, 0.025]
    size: [0.03, 0.09, 0.018]
    yaw: 0.0
