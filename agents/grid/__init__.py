"""Occupancy grids shared by every map user: the robot, the headset, the simulator, the
coordinator's map mergers, the console, the recorder's folds and the viewer.

Core layer: imports nothing of ours but ``bus_schema``. ``geometry`` (where a grid sits,
the cell values), ``rays`` (the cells a beam traverses), ``deltas`` (map deltas: folding,
pasting, publishing), ``edits`` (a supervisor's map edit as cells), ``render`` (grey
images). Everything is vectorised numpy or compiled; nothing loops over cells in Python.
"""
