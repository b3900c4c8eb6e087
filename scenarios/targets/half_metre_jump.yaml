# apps/target.py --waypoints: the start held for 3 s, then a jump of 0.5 m along
# the task frame's y (offsets from the start pose, m; docs/hardware.md, "Four
# terminals: targets streamed live").
- {time: 0.0, position: [0.0, 0.0, 0.0]}
- {time: 3.0, position: [0.0, 0.0, 0.0]}
- {time: 3.05, position: [0.0, 0.5, 0.0]}
