# Variations on the demo dance, to show the other kinds of offsets and the per-group priorities.
# Run the README's main command first (it writes out/demo/demo_dance.bvh), then
#   .venv/bin/dynamimic run examples/demo_variations.yaml -o out/variations
mocap: ../out/demo/demo_dance.bvh
robot: talos
dynamics:
  feedforward: true              # add q̈* to the posture PD
stack:
  posture:
    priority: 100
    kp: 100
    groups:
      left_arm: {priority: 110, kp: 50}   # the left arm's posture yields to the hand edit
  balance: {priority: 60, height_priority: 62, kp: 100}
  swing_feet: {priority: 61, orientation_priority: 65, kp: 400}
edits:
  - task: operational
    name: left hand out and up
    frame: arm_left_7_link
    axes: [y, z]
    window: [1.0, 3.0]
    offset: {kind: keyframes, times: [1.0, 1.5, 2.5, 3.0], values: [[0, 0], [0.05, 0.08], [0.05, 0.08], [0, 0]]}
    priority: 90
  - task: operational
    name: head nod
    frame: head_2_link
    axes: [pitch]
    window: [0.5, 2.5]
    offset: {kind: sinusoid, amplitude: [0.1], frequency: 1.5, phase: 0.0}
    priority: 90
  - task: slide
    name: slide left foot back
    foot: left_sole_link
    window: [5.0, 5.5]
    displacement: [-0.02, 0.0]
    priority: 20
