# humanoid-10 with markers round every segment, as a printed band would put them (36
# markers): the arms on all four long faces (front, top, back, bottom), the thighs and
# shins on front, back and outer side, the pelvis and chest on front, back and both sides
# (their hidden inner faces left out: the legs and the torso cover them). The faces of
# humanoid-10x2 keep their ids (0-19); the added markers are 20-35, each sized to fit its
# face of the segment's box. Same segments, joints and primary markers as humanoid-10
# (the paper's rig).
# Rest pose: T-pose. Segment frames: x = the puppet's left, y = up, z = forward (facing
# the camera). Metres; joint limits in degrees (hinges: flexion is positive).
name: humanoid-10x4
marker_dictionary: 4x4_50
segments:
  - name: pelvis
    parent: null
    joint: {dof: 6}
    position: [0.0, 0.15, 0.0]
    length: 0.03
    direction: [0, 1, 0]
    markers:
      - {id: 0, size: 0.025, position: [0.0, 0.01, 0.016]}
      - {id: 10, size: 0.02, position: [0.018, 0.01, 0.0], rotation: [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]}
      - {id: 20, size: 0.02, position: [-0.018, 0.01, 0.0], rotation: [[0, 0, -1], [0, 1, 0], [1, 0, 0]]}
      - {id: 21, size: 0.025, position: [0.0, 0.01, -0.016], rotation: [[-1, 0, 0], [0, 1, 0], [0, 0, -1]]}
  - name: chest
    parent: pelvis
    joint: {dof: 3, limits_deg: [[-70, 70], [-40, 90], [-50, 50]]}
    position: [0.0, 0.03, 0.0]
    length: 0.09
    direction: [0, 1, 0]
    markers:
      - {id: 1, size: 0.03, position: [0.0, 0.05, 0.018]}
      - {id: 11, size: 0.024, position: [-0.022, 0.05, 0.0], rotation: [[0, 0, -1], [0, 1, 0], [1, 0, 0]]}
      - {id: 22, size: 0.024, position: [0.022, 0.05, 0.0], rotation: [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]}
      - {id: 23, size: 0.03, position: [0.0, 0.05, -0.018], rotation: [[-1, 0, 0], [0, 1, 0], [0, 0, -1]]}
  - name: upper_arm_l
    parent: chest
    joint: {dof: 3}
    position: [0.045, 0.08, 0.0]
    length: 0.06
    direction: [1, 0, 0]
    markers:
      - {id: 2, size: 0.02, position: [0.03, 0.0, 0.012]}
      - {id: 12, size: 0.016, position: [0.03, 0.0145, 0.0], rotation: [[1, 0, 0], [0, 0, 1], [0, -1, 0]]}
      - {id: 24, size: 0.02, position: [0.03, 0.0, -0.012], rotation: [[-1, 0, 0], [0, 1, 0], [0, 0, -1]]}
      - {id: 25, size: 0.016, position: [0.03, -0.0145, 0.0], rotation: [[1, 0, 0], [0, 0, -1], [0, 1, 0]]}
  - name: forearm_l
    parent: upper_arm_l
    joint: {dof: 1, axis: [0, -1, 0], limits_deg: [-10, 160]}
    position: [0.06, 0.0, 0.0]
    length: 0.055
    direction: [1, 0, 0]
    markers:
      - {id: 3, size: 0.02, position: [0.03, 0.0, 0.01]}
      - {id: 13, size: 0.014, position: [0.03, 0.0145, 0.0], rotation: [[1, 0, 0], [0, 0, 1], [0, -1, 0]]}
      - {id: 26, size: 0.02, position: [0.03, 0.0, -0.01], rotation: [[-1, 0, 0], [0, 1, 0], [0, 0, -1]]}
      - {id: 27, size: 0.014, position: [0.03, -0.0145, 0.0], rotation: [[1, 0, 0], [0, 0, -1], [0, 1, 0]]}
  - name: upper_arm_r
    parent: chest
    joint: {dof: 3}
    position: [-0.045, 0.08, 0.0]
    length: 0.06
    direction: [-1, 0, 0]
    markers:
      - {id: 4, size: 0.02, position: [-0.03, 0.0, 0.012]}
      - {id: 14, size: 0.016, position: [-0.03, 0.0145, 0.0], rotation: [[1, 0, 0], [0, 0, 1], [0, -1, 0]]}
      - {id: 28, size: 0.02, position: [-0.03, 0.0, -0.012], rotation: [[-1, 0, 0], [0, 1, 0], [0, 0, -1]]}
      - {id: 29, size: 0.016, position: [-0.03, -0.0145, 0.0], rotation: [[1, 0, 0], [0, 0, -1], [0, 1, 0]]}
  - name: forearm_r
    parent: upper_arm_r
    joint: {dof: 1, axis: [0, 1, 0], limits_deg: [-10, 160]}
    position: [-0.06, 0.0, 0.0]
    length: 0.055
    direction: [-1, 0, 0]
    markers:
      - {id: 5, size: 0.02, position: [-0.03, 0.0, 0.01]}
      - {id: 15, size: 0.014, position: [-0.03, 0.0145, 0.0], rotation: [[1, 0, 0], [0, 0, 1], [0, -1, 0]]}
      - {id: 30, size: 0.02, position: [-0.03, 0.0, -0.01], rotation: [[-1, 0, 0], [0, 1, 0], [0, 0, -1]]}
      - {id: 31, size: 0.014, position: [-0.03, -0.0145, 0.0], rotation: [[1, 0, 0], [0, 0, -1], [0, 1, 0]]}
  - name: thigh_l
    parent: pelvis
    joint: {dof: 3}
    position: [0.025, -0.01, 0.0]
    length: 0.075
    direction: [0, -1, 0]
    markers:
      - {id: 6, size: 0.02, position: [0.0, -0.035, 0.013]}
      - {id: 16, size: 0.02, position: [0.0, -0.035, -0.013], rotation: [[-1, 0, 0], [0, 1, 0], [0, 0, -1]]}
      - {id: 32, size: 0.02, position: [0.013, -0.035, 0.0], rotation: [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]}
  - name: shin_l
    parent: thigh_l
    joint: {dof: 1, axis: [1, 0, 0], limits_deg: [-10, 160]}
    position: [0.0, -0.075, 0.0]
    length: 0.07
    direction: [0, -1, 0]
    markers:
      - {id: 7, size: 0.02, position: [0.0, -0.035, 0.011]}
      - {id: 17, size: 0.02, position: [0.0, -0.035, -0.011], rotation: [[-1, 0, 0], [0, 1, 0], [0, 0, -1]]}
      - {id: 33, size: 0.018, position: [0.012, -0.035, 0.0], rotation: [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]}
  - name: thigh_r
    parent: pelvis
    joint: {dof: 3}
    position: [-0.025, -0.01, 0.0]
    length: 0.075
    direction: [0, -1, 0]
    markers:
      - {id: 8, size: 0.02, position: [0.0, -0.035, 0.013]}
      - {id: 18, size: 0.02, position: [0.0, -0.035, -0.013], rotation: [[-1, 0, 0], [0, 1, 0], [0, 0, -1]]}
      - {id: 34, size: 0.02, position: [-0.013, -0.035, 0.0], rotation: [[0, 0, -1], [0, 1, 0], [1, 0, 0]]}
  - name: shin_r
    parent: thigh_r
    joint: {dof: 1, axis: [1, 0, 0], limits_deg: [-10, 160]}
    position: [0.0, -0.075, 0.0]
    length: 0.07
    direction: [0, -1, 0]
    markers:
      - {id: 9, size: 0.02, position: [0.0, -0.035, 0.011]}
      - {id: 19, size: 0.02, position: [0.0, -0.035, -0.011], rotation: [[-1, 0, 0], [0, 1, 0], [0, 0, -1]]}
      - {id: 35, size: 0.018, position: [-0.012, -0.035, 0.0], rotation: [[0, 0, -1], [0, 1, 0], [1, 0, 0]]}
