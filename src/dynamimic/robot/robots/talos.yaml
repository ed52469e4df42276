# Talos (PAL Robotics / LAAS), the open successor of the paper's HRP-2.
# Paths starting with "example-robot-data/" resolve inside the example-robot-data package.
name: talos
urdf: example-robot-data/talos_data/robots/talos_reduced.urdf
srdf: example-robot-data/talos_data/srdf/talos.srdf
reference_posture: half_sitting          # a group_state of the SRDF

# Joint values that override the reference posture to give the calibration T-pose (legs straight,
# arms horizontal): the posture that the human shows at the mocap's calibration frame.
calibration_posture:
  leg_left_3_joint: 0.0
  leg_left_4_joint: 0.0
  leg_left_5_joint: 0.0
  leg_left_6_joint: 0.0
  leg_right_3_joint: 0.0
  leg_right_4_joint: 0.0
  leg_right_5_joint: 0.0
  leg_right_6_joint: 0.0
  torso_2_joint: 0.0
  arm_left_1_joint: 0.0
  arm_left_2_joint: 1.5708
  arm_left_3_joint: 0.0
  arm_left_4_joint: 0.0
  arm_left_7_joint: 0.0
  arm_right_1_joint: 0.0
  arm_right_2_joint: -1.5708
  arm_right_3_joint: 0.0
  arm_right_4_joint: 0.0
  arm_right_7_joint: 0.0

# Rigid planar contacts (paper §II-B): vertices in the sole frame, a rectangle around the sole
# (the URDF's sole collision box is 0.21 x 0.13 m).
contacts:
  friction: 0.6
  soles:
    - frame: left_sole_link
      vertices: [[0.10, 0.065, 0.0], [0.10, -0.065, 0.0], [-0.10, -0.065, 0.0], [-0.10, 0.065, 0.0]]
    - frame: right_sole_link
      vertices: [[0.10, 0.065, 0.0], [0.10, -0.065, 0.0], [-0.10, -0.065, 0.0], [-0.10, 0.065, 0.0]]

joint_groups:
  left_leg: [leg_left_1_joint, leg_left_2_joint, leg_left_3_joint, leg_left_4_joint, leg_left_5_joint, leg_left_6_joint]
  right_leg: [leg_right_1_joint, leg_right_2_joint, leg_right_3_joint, leg_right_4_joint, leg_right_5_joint, leg_right_6_joint]
  torso: [torso_1_joint, torso_2_joint]
  left_arm: [arm_left_1_joint, arm_left_2_joint, arm_left_3_joint, arm_left_4_joint, arm_left_5_joint, arm_left_6_joint, arm_left_7_joint]
  right_arm: [arm_right_1_joint, arm_right_2_joint, arm_right_3_joint, arm_right_4_joint, arm_right_5_joint, arm_right_6_joint, arm_right_7_joint]
  head: [head_1_joint, head_2_joint]
  grippers: [gripper_left_joint, gripper_right_joint]

# Human body (cgspeed CMU names) -> robot frame, with the weights of eq. (28): position (per m²)
# and orientation (per rad²). `parent` is the mapped body one segment up: the human is scaled
# segment by segment to the robot's lengths along this tree. `contact` names the sole a foot drives.
mocap_map:
  - {body: Hips,        frame: base_link,        position: 10.0, orientation: 1.0}
  - {body: Spine1,      frame: torso_2_link,     position: 0.0,  orientation: 1.0, parent: Hips}
  - {body: Head,        frame: head_2_link,      position: 0.0,  orientation: 0.3, parent: Spine1}
  - {body: LeftUpLeg,   frame: leg_left_3_link,  position: 1.0,  orientation: 0.0, parent: Hips}
  - {body: LeftLeg,     frame: leg_left_4_link,  position: 3.0,  orientation: 0.0, parent: LeftUpLeg}
  - {body: LeftFoot,    frame: left_sole_link,   position: 10.0, orientation: 1.0, parent: LeftLeg, contact: left_sole_link}
  - {body: RightUpLeg,  frame: leg_right_3_link, position: 1.0,  orientation: 0.0, parent: Hips}
  - {body: RightLeg,    frame: leg_right_4_link, position: 3.0,  orientation: 0.0, parent: RightUpLeg}
  - {body: RightFoot,   frame: right_sole_link,  position: 10.0, orientation: 1.0, parent: RightLeg, contact: right_sole_link}
  - {body: LeftArm,     frame: arm_left_2_link,  position: 1.0,  orientation: 0.0, parent: Spine1}
  - {body: LeftForeArm, frame: arm_left_4_link,  position: 3.0,  orientation: 0.0, parent: LeftArm}
  - {body: LeftHand,    frame: arm_left_7_link,  position: 3.0,  orientation: 0.1, parent: LeftForeArm}
  - {body: RightArm,    frame: arm_right_2_link, position: 1.0,  orientation: 0.0, parent: Spine1}
  - {body: RightForeArm, frame: arm_right_4_link, position: 3.0, orientation: 0.0, parent: RightArm}
  - {body: RightHand,   frame: arm_right_7_link, position: 3.0,  orientation: 0.1, parent: RightForeArm}
