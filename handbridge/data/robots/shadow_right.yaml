# Shadow Hand E3M5 (right): retargeting config. Units: m, rad, s, Hz.
# Generated from the model's geometry at the neutral pose and the median real hand of
# ../shared/data (scale = mean robot/human finger length over index, middle, ring; the
# translation puts the human MCP row on the robot's finger bases), then kept by hand.
name: shadow_right
display_name: Shadow Hand E3M5 (right)
kind: hand
robot: {menagerie: shadow_hand, side: right}
palm_body: rh_palm
default_method: fingertip
fingertips:  # human finger -> robot site (added at body/pos: the model has no tip sites)
  thumb: {site: rh_thtip_site, body: rh_thdistal, pos: [0, 0, 0.028]}
  index: {site: rh_fftip_site, body: rh_ffdistal, pos: [0, 0, 0.025]}
  middle: {site: rh_mftip_site, body: rh_mfdistal, pos: [0, 0, 0.025]}
  ring: {site: rh_rftip_site, body: rh_rfdistal, pos: [0, 0, 0.025]}
  little: {site: rh_lftip_site, body: rh_lfdistal, pos: [0, 0, 0.025]}
scaling:  # p_palm = rotation @ (scale * p_hand) + translation
  scale: 1.125
  rotation:
    - [0, 1, 0]
    - [-1, 0, 0]
    - [0, 0, 1]
  translation: [0.0083, 0.0073, -0.0067]
  finger_scales:  # robot finger length / (scale * human finger length), about each base
    index: 1.056
    middle: 0.905
    ring: 1.04
    little: 1.293
    thumb: 0.85  # fitted, not a length ratio (the robot thumb is longer): full-length
    # targets overshoot its reach (median 12 -> 2 mm on ../shared/data)
freeze:  # joints the retargeters hold (the wrist: targets are palm-relative)
  rh_WRJ1: 0.0
  rh_WRJ2: 0.0
couplings:  # the IK keeps q[joint] = ratio * q[follows] + offset
  - {joint: rh_FFJ1, follows: rh_FFJ2, ratio: 1.0}
  - {joint: rh_MFJ1, follows: rh_MFJ2, ratio: 1.0}
  - {joint: rh_RFJ1, follows: rh_RFJ2, ratio: 1.0}
  - {joint: rh_LFJ1, follows: rh_LFJ2, ratio: 1.0}
joint_map:  # q[robot] = scale * angle[human] + offset, clamped (signs from the model)
  - {human: thumb_cmc_abd, robot: rh_THJ5, scale: 1.0, offset: 0.0}
  - {human: thumb_cmc_flex, robot: rh_THJ4, scale: 1.0, offset: 0.0}
  - {human: thumb_mcp, robot: rh_THJ2, scale: 1.0, offset: 0.0}
  - {human: thumb_ip, robot: rh_THJ1, scale: 1.0, offset: 0.0}
  - {human: index_mcp_abd, robot: rh_FFJ4, scale: -1.0, offset: 0.0}
  - {human: index_mcp_flex, robot: rh_FFJ3, scale: 1.0, offset: 0.0}
  - {human: index_pip, robot: rh_FFJ2, scale: 1.0, offset: 0.0}
  - {human: index_dip, robot: rh_FFJ1, scale: 1.0, offset: 0.0}
  - {human: middle_mcp_abd, robot: rh_MFJ4, scale: -1.0, offset: 0.0}
  - {human: middle_mcp_flex, robot: rh_MFJ3, scale: 1.0, offset: 0.0}
  - {human: middle_pip, robot: rh_MFJ2, scale: 1.0, offset: 0.0}
  - {human: middle_dip, robot: rh_MFJ1, scale: 1.0, offset: 0.0}
  - {human: ring_mcp_abd, robot: rh_RFJ4, scale: 1.0, offset: 0.0}
  - {human: ring_mcp_flex, robot: rh_RFJ3, scale: 1.0, offset: 0.0}
  - {human: ring_pip, robot: rh_RFJ2, scale: 1.0, offset: 0.0}
  - {human: ring_dip, robot: rh_RFJ1, scale: 1.0, offset: 0.0}
  - {human: little_mcp_abd, robot: rh_LFJ4, scale: 1.0, offset: 0.0}
  - {human: little_mcp_flex, robot: rh_LFJ3, scale: 1.0, offset: 0.0}
  - {human: little_pip, robot: rh_LFJ2, scale: 1.0, offset: 0.0}
  - {human: little_dip, robot: rh_LFJ1, scale: 1.0, offset: 0.0}
collision:  # body groups kept apart by the IK (fingertips vs phalanges)
  min_distance: 0.002
  detection_distance: 0.01
  pairs:
    - [[rh_ffproximal, rh_ffmiddle, rh_ffdistal], [rh_mfproximal, rh_mfmiddle, rh_mfdistal, rh_rfproximal, rh_rfmiddle, rh_rfdistal, rh_lfproximal, rh_lfmiddle, rh_lfdistal, rh_thproximal, rh_thmiddle, rh_thdistal]]
    - [[rh_mfproximal, rh_mfmiddle, rh_mfdistal], [rh_rfproximal, rh_rfmiddle, rh_rfdistal, rh_lfproximal, rh_lfmiddle, rh_lfdistal, rh_thproximal, rh_thmiddle, rh_thdistal]]
    - [[rh_rfproximal, rh_rfmiddle, rh_rfdistal], [rh_lfproximal, rh_lfmiddle, rh_lfdistal, rh_thproximal, rh_thmiddle, rh_thdistal]]
    - [[rh_lfproximal, rh_lfmiddle, rh_lfdistal], [rh_thproximal, rh_thmiddle, rh_thdistal]]
    - [[rh_thdistal, rh_thmiddle], [rh_palm, rh_lfmetacarpal]]
ik:
  max_iterations: 4
  posture_cost: 0.001
  velocity_limit: 12.0
  rate: 30.0
  success_tolerance: 0.01
safety:
  penetration_tolerance: 0.001
  backoff_steps: 8
filter:
  kind: none  # lowpass | one_euro for noisy live input
  min_cutoff: 1.0
  beta: 20.0
