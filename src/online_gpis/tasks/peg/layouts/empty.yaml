# The empty board used to learn the freespace dynamics: no walls.
name: empty
hole: [0.3, 0.3]
start: [0.0, 0.0]
boxes: []
