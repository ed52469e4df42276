# A real CMU clip (05_12: arms held high, tendus, upper-body rotation) with both hands raised 5 cm
# more while the arms are up. The clip is in ../shared next to the repository (see its README).
# Run:  dynamimic run examples/cmu_05_12_raised_hands.yaml -o out/05_12
mocap: ../../shared/data/mocap/cmu_05_12_dance.bvh
robot: talos
retarget:
  bvh_scale: null              # CMU units are recognised from the skeleton
dynamics:
  dt: 0.001
  duration: 6.0                # only the first 6 s of the 11.3 s clip
  friction: true
  torque_limits: true
  joint_limits: true
  feedforward: true            # add q̈* to the posture PD
stack:
  posture:
    priority: 100
    kp: 100
    groups:
      left_arm: {priority: 110}   # the arms' posture yields to the hand edits
      right_arm: {priority: 110}
  balance: {priority: 60, kp: 100}
  swing_feet: {priority: 50, kp: 400}
edits:
  - task: operational
    name: raise left hand
    frame: arm_left_7_link
    axes: [z]
    window: [1.0, 5.0]
    offset: {kind: constant, value: [0.05]}
    priority: 90
  - task: operational
    name: raise right hand
    frame: arm_right_7_link
    axes: [z]
    window: [1.0, 5.0]
    offset: {kind: keyframes, times: [1.0, 2.0, 4.0, 5.0], values: [[0.0], [0.05], [0.05], [0.0]]}
    priority: 90
