# The puppet most people can buy: a 30 cm (12 in) wooden artist's mannequin (beech or pine,
# ball-and-peg joints, on a stand). Same ten segments, joints, limits and marker ids as
# humanoid-10, so motion retrieval and retargeting use it unchanged; docs/puppet.md is the
# guide for building it (where each marker goes, mounting, print size, light, camera).
#
# Rest pose: T-pose (arms out sideways, legs straight). Segment frames: x = the mannequin's
# left, y = up, z = forward (facing the camera). Metres; joint limits in degrees. Every
# marker sits on the segment's front face (z) and reads upright when the mannequin stands in
# its T-pose facing the camera.
#
# Dimensions (mm): the nominal ones of the common 30 cm mannequin, from its design canon
# (about 7.5 heads of 40 mm: standing height 300 without the stand, hip joints 152 above the
# soles, knees 80, ankles 10, waist ball 185, shoulder joints 245) and its usual parts. They
# are not a caliper measurement of one product: makes differ by a few millimetres, so
# measure yours (joint centre to joint centre) and edit this file, or calibrate it
# (`puppetcap rig calibrate`, docs/puppet.md).
#
#   part        length (joint to joint)  block / limb cross-section   marker (black square)
#   pelvis      hips 152 -> waist 185     45 wide, 40 tall, 30 deep    20 mm, front, centre 12
#                                                                      above the hip joints
#   chest       waist 185 -> neck 255     50 wide, 65 tall, 32 deep    25 mm, front, centre 35
#                                                                      above the waist ball
#   upper arm   55 (shoulder to elbow)    round, 14 diameter           18 mm card, centre 37
#                                                                      from the shoulder
#   forearm     48 (elbow to wrist)       round, 12 diameter           18 mm card, centre 22
#                                                                      from the elbow
#   thigh       72 (hip to knee)          round, 22 tapering to 16     20 mm card, centre 34
#                                                                      below the hip
#   shin        70 (knee to ankle)        round, 16 tapering to 12     18 mm card, centre 30
#                                                                      below the knee
#   Shoulder joints 66 apart, hip joints 30 apart. The head (40), hands (28) and feet (38)
#   carry no marker (the tracked pose has no head, hand or foot joints).
#
# Markers on the round limbs sit on 1 mm card glued to a flat spot sanded on the front, so
# each marker's plane is the limb's radius (less the sanded 0.5 mm) plus the card in front
# of the bone; the card (marker plus its white margin, 20 % of the side each way) overhangs
# a thin limb. The blocks' markers sit on the flat front of the block. The virtual studio
# draws each segment as the box around its marker card and bone (puppetcap.rig.geometry),
# so its chest and pelvis are a little narrower than the wooden blocks above.
# Marker sizes and places were chosen with `puppetcap eval tracking --rig
# humanoid-10,wooden-mannequin-30cm` (docs/puppet.md): the upper-arm markers sit towards
# the elbow and the pelvis marker is 20 mm so that hanging arms cover them less.
name: wooden-mannequin-30cm
marker_dictionary: 4x4_50
segments:
  - name: pelvis
    parent: null
    joint: {dof: 6}
    position: [0.0, 0.16, 0.0]
    length: 0.025
    direction: [0, 1, 0]
    marker: {id: 0, size: 0.02, position: [0.0, 0.004, 0.0155]}
  - name: chest
    parent: pelvis
    joint: {dof: 3, limits_deg: [[-70, 70], [-40, 90], [-50, 50]]}
    position: [0.0, 0.025, 0.0]
    length: 0.07
    direction: [0, 1, 0]
    marker: {id: 1, size: 0.025, position: [0.0, 0.035, 0.0165]}
  - name: upper_arm_l
    parent: chest
    joint: {dof: 3}
    position: [0.033, 0.06, 0.0]
    length: 0.055
    direction: [1, 0, 0]
    marker: {id: 2, size: 0.018, position: [0.037, 0.0, 0.0075]}
  - name: forearm_l
    parent: upper_arm_l
    joint: {dof: 1, axis: [0, -1, 0], limits_deg: [-10, 160]}
    position: [0.055, 0.0, 0.0]
    length: 0.048
    direction: [1, 0, 0]
    marker: {id: 3, size: 0.018, position: [0.022, 0.0, 0.0065]}
  - name: upper_arm_r
    parent: chest
    joint: {dof: 3}
    position: [-0.033, 0.06, 0.0]
    length: 0.055
    direction: [-1, 0, 0]
    marker: {id: 4, size: 0.018, position: [-0.037, 0.0, 0.0075]}
  - name: forearm_r
    parent: upper_arm_r
    joint: {dof: 1, axis: [0, 1, 0], limits_deg: [-10, 160]}
    position: [-0.055, 0.0, 0.0]
    length: 0.048
    direction: [-1, 0, 0]
    marker: {id: 5, size: 0.018, position: [-0.022, 0.0, 0.0065]}
  - name: thigh_l
    parent: pelvis
    joint: {dof: 3}
    position: [0.015, -0.008, 0.0]
    length: 0.072
    direction: [0, -1, 0]
    marker: {id: 6, size: 0.02, position: [0.0, -0.034, 0.011]}
  - name: shin_l
    parent: thigh_l
    joint: {dof: 1, axis: [1, 0, 0], limits_deg: [-10, 160]}
    position: [0.0, -0.072, 0.0]
    length: 0.07
    direction: [0, -1, 0]
    marker: {id: 7, size: 0.018, position: [0.0, -0.03, 0.009]}
  - name: thigh_r
    parent: pelvis
    joint: {dof: 3}
    position: [-0.015, -0.008, 0.0]
    length: 0.072
    direction: [0, -1, 0]
    marker: {id: 8, size: 0.02, position: [0.0, -0.034, 0.011]}
  - name: shin_r
    parent: thigh_r
    joint: {dof: 1, axis: [1, 0, 0], limits_deg: [-10, 160]}
    position: [0.0, -0.072, 0.0]
    length: 0.07
    direction: [0, -1, 0]
    marker: {id: 9, size: 0.018, position: [0.0, -0.03, 0.009]}
