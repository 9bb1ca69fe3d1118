# Robotiq 2F-85 parallel gripper: pinch retargeting. Units: m, rad.
# The human thumb-index distance maps linearly onto the opening (pad to pad):
# closed_aperture and below closes the gripper, open_aperture and above opens it.
name: robotiq_2f85
display_name: Robotiq 2F-85 gripper
kind: gripper
robot: {menagerie: robotiq_2f85, side: right}
palm_body: base
default_method: gripper
fingertips:  # the pads stand in for thumb and index (sites added at the pad bodies)
  thumb: {site: right_pad_site, body: right_pad, pos: [0, 0, 0]}
  index: {site: left_pad_site, body: left_pad, pos: [0, 0, 0]}
gripper:
  closed_aperture: 0.02
  open_aperture: 0.10
  left_pad: left_pad
  right_pad: right_pad
  table_points: 17
ik:
  success_tolerance: 0.002
safety:
  penetration_tolerance: 0.001
  backoff_steps: 8
