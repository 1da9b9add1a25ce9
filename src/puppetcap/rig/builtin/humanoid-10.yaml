# The paper's puppet: ten segments, one printed marker each, about 30 cm tall.
# Rest pose: T-pose. Segment frames: x = the puppet's left, y = up, z = forward (facing
# the camera). Metres; joint limits in degrees (hinges: flexion is positive).
name: humanoid-10
marker_dictionary: 4x4_50
segments:
  - name: pelvis
    parent: null
    joint: {dof: 6}
    position: [0.0, 0.15, 0.0]
    length: 0.03
    direction: [0, 1, 0]
    marker: {id: 0, size: 0.025, position: [0.0, 0.01, 0.016]}
  - name: chest
    parent: pelvis
    joint: {dof: 3, limits_deg: [[-70, 70], [-40, 90], [-50, 50]]}
    position: [0.0, 0.03, 0.0]
    length: 0.09
    direction: [0, 1, 0]
    marker: {id: 1, size: 0.03, position: [0.0, 0.05, 0.018]}
  - name: upper_arm_l
    parent: chest
    joint: {dof: 3}
    position: [0.045, 0.08, 0.0]
    length: 0.06
    direction: [1, 0, 0]
    marker: {id: 2, size: 0.02, position: [0.03, 0.0, 0.012]}
  - name: forearm_l
    parent: upper_arm_l
    joint: {dof: 1, axis: [0, -1, 0], limits_deg: [-10, 160]}
    position: [0.06, 0.0, 0.0]
    length: 0.055
    direction: [1, 0, 0]
    marker: {id: 3, size: 0.02, position: [0.03, 0.0, 0.01]}
  - name: upper_arm_r
    parent: chest
    joint: {dof: 3}
    position: [-0.045, 0.08, 0.0]
    length: 0.06
    direction: [-1, 0, 0]
    marker: {id: 4, size: 0.02, position: [-0.03, 0.0, 0.012]}
  - name: forearm_r
    parent: upper_arm_r
    joint: {dof: 1, axis: [0, 1, 0], limits_deg: [-10, 160]}
    position: [-0.06, 0.0, 0.0]
    length: 0.055
    direction: [-1, 0, 0]
    marker: {id: 5, size: 0.02, position: [-0.03, 0.0, 0.01]}
  - name: thigh_l
    parent: pelvis
    joint: {dof: 3}
    position: [0.025, -0.01, 0.0]
    length: 0.075
    direction: [0, -1, 0]
    marker: {id: 6, size: 0.02, position: [0.0, -0.035, 0.013]}
  - name: shin_l
    parent: thigh_l
    joint: {dof: 1, axis: [1, 0, 0], limits_deg: [-10, 160]}
    position: [0.0, -0.075, 0.0]
    length: 0.07
    direction: [0, -1, 0]
    marker: {id: 7, size: 0.02, position: [0.0, -0.035, 0.011]}
  - name: thigh_r
    parent: pelvis
    joint: {dof: 3}
    position: [-0.025, -0.01, 0.0]
    length: 0.075
    direction: [0, -1, 0]
    marker: {id: 8, size: 0.02, position: [0.0, -0.035, 0.013]}
  - name: shin_r
    parent: thigh_r
    joint: {dof: 1, axis: [1, 0, 0], limits_deg: [-10, 160]}
    position: [0.0, -0.075, 0.0]
    length: 0.07
    direction: [0, -1, 0]
    marker: {id: 9, size: 0.02, position: [0.0, -0.035, 0.011]}
