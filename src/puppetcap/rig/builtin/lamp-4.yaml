# A desk lamp: base, lower arm (ball joint), upper arm (elbow hinge), shade (ball joint).
# Rest pose: arms straight up, shade pointing forward. Frames: x = left, y = up,
# z = forward. AprilTag 36h11 markers. Metres; limits in degrees.
name: lamp-4
marker_dictionary: apriltag_36h11
segments:
  - name: base
    parent: null
    joint: {dof: 6}
    position: [0.0, 0.0, 0.0]
    length: 0.02
    direction: [0, 1, 0]
    marker: {id: 0, size: 0.03, position: [0.0, 0.01, 0.04]}
  - name: lower_arm
    parent: base
    joint: {dof: 3}
    position: [0.0, 0.02, 0.0]
    length: 0.12
    direction: [0, 1, 0]
    marker: {id: 1, size: 0.025, position: [0.0, 0.06, 0.01]}
  - name: upper_arm
    parent: lower_arm
    joint: {dof: 1, axis: [1, 0, 0], limits_deg: [-150, 150]}
    position: [0.0, 0.12, 0.0]
    length: 0.1
    direction: [0, 1, 0]
    marker: {id: 2, size: 0.025, position: [0.0, 0.05, 0.01]}
  - name: shade
    parent: upper_arm
    joint: {dof: 3}
    position: [0.0, 0.1, 0.0]
    length: 0.05
    direction: [0, 0, 1]
    marker:
      id: 3
      size: 0.03
      position: [0.0, 0.025, 0.03]
      rotation: [[1, 0, 0], [0, 0, 1], [0, -1, 0]]
