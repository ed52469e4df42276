# The embedded demo: the demo dance (written next to this file as demo_dance.bvh) with the paper's
# three edits (§VI): the knee bounce enhanced at the frequency found by the wavelet analysis, the right
# hand raised, and a slide of the left foot while the ZMP lies in the right foot alone.
mocap: demo_dance.bvh
robot: talos
dynamics:
  dt: 0.001
  feedforward: false
stack:                       # smaller priority numbers are solved first
  posture: {priority: 100, kp: 100}
  balance: {priority: 60, height_priority: 62, kp: 100}
  swing_feet: {priority: 61, orientation_priority: 65, kp: 400}
edits:
  - task: operational
    name: knee bounce (right)
    frame: leg_right_4_link
    axes: [x]
    window: auto                       # the windows where the knee joint oscillates in q*
    oscillation_of: leg_right_4_joint
    offset: {kind: sinusoid, amplitude: [0.01], frequency: auto, phase: auto}
    priority: 80
  - task: operational
    name: knee bounce (left)
    frame: leg_left_4_link
    axes: [x]
    window: auto
    oscillation_of: leg_left_4_joint
    offset: {kind: sinusoid, amplitude: [0.01], frequency: auto, phase: auto}
    priority: 80
  - task: operational
    name: raise right hand
    frame: arm_right_7_link
    axes: [z]
    window: [2.0, 8.5]
    offset: {kind: constant, value: [0.10]}
    priority: 80
  - task: slide
    name: slide left foot
    foot: left_sole_link
    window: auto                       # where the ZMP of the posture-only motion lies in the right foot
    displacement: [0.04, 0.0]
    priority: 20
