# Shadow Hand E3M5 (left): retargeting config. Units: m, rad, s, Hz.
# Generated from the model's geometry at the neutral pose and the median real hand of
# ../shared/data (scale = mean robot/human finger length over index, middle, ring; the
# translation puts the human MCP row on the robot's finger bases), then kept by hand.
name: shadow_left
display_name: Shadow Hand E3M5 (left)
kind: hand
robot: {menagerie: shadow_hand, side: left}
palm_body: lh_palm
default_method: fingertip
fingertips:  # human finger -> robot site (added at body/pos: the model has no tip sites)
  thumb: {site: lh_thtip_site, body: lh_thdistal, pos: [0, 0, 0.028]}
  index: {site: lh_fftip_site, body: lh_ffdistal, pos: [0, 0, 0.025]}
  middle: {site: lh_mftip_site, body: lh_mfdistal, pos: [0, 0, 0.025]}
  ring: {site: lh_rftip_site, body: lh_rfdistal, pos: [0, 0, 0.025]}
  little: {site: lh_lftip_site, body: lh_lfdistal, pos: [0, 0, 0.025]}
scaling:  # p_palm = rotation @ (scale * p_hand) + translation
  scale: 1.125
  rotation:
    - [0, -1, 0]
    - [1, 0, 0]
    - [0, 0, 1]
  translation: [-0.0083, 0.0073, -0.0067]
  finger_scales:  # robot finger length / (scale * human finger length), about each base
    index: 1.056
    middle: 0.905
    ring: 1.04
    little: 1.293
    thumb: 0.85  # fitted, not a length ratio (the robot thumb is longer): full-length
    # targets overshoot its reach (median 12 -> 2 mm on ../shared/data)
freeze:  # joints the retargeters hold (the wrist: targets are palm-relative)
  lh_WRJ1: 0.0
  lh_WRJ2: 0.0
couplings:  # the IK keeps q[joint] = ratio * q[follows] + offset
  - {joint: lh_FFJ1, follows: lh_FFJ2, ratio: 1.0}
  - {joint: lh_MFJ1, follows: lh_MFJ2, ratio: 1.0}
  - {joint: lh_RFJ1, follows: lh_RFJ2, ratio: 1.0}
  - {joint: lh_LFJ1, follows: lh_LFJ2, ratio: 1.0}
joint_map:  # q[robot] = scale * angle[human] + offset, clamped (signs from the model)
  - {human: thumb_cmc_abd, robot: lh_THJ5, scale: 1.0, offset: 0.0}
  - {human: thumb_cmc_flex, robot: lh_THJ4, scale: 1.0, offset: 0.0}
  - {human: thumb_mcp, robot: lh_THJ2, scale: 1.0, offset: 0.0}
  - {human: thumb_ip, robot: lh_THJ1, scale: 1.0, offset: 0.0}
  - {human: index_mcp_abd, robot: lh_FFJ4, scale: -1.0, offset: 0.0}
  - {human: index_mcp_flex, robot: lh_FFJ3, scale: 1.0, offset: 0.0}
  - {human: index_pip, robot: lh_FFJ2, scale: 1.0, offset: 0.0}
  - {human: index_dip, robot: lh_FFJ1, scale: 1.0, offset: 0.0}
  - {human: middle_mcp_abd, robot: lh_MFJ4, scale: -1.0, offset: 0.0}
  - {human: middle_mcp_flex, robot: lh_MFJ3, scale: 1.0, offset: 0.0}
  - {human: middle_pip, robot: lh_MFJ2, scale: 1.0, offset: 0.0}
  - {human: middle_dip, robot: lh_MFJ1, scale: 1.0, offset: 0.0}
  - {human: ring_mcp_abd, robot: lh_RFJ4, scale: 1.0, offset: 0.0}
  - {human: ring_mcp_flex, robot: lh_RFJ3, scale: 1.0, offset: 0.0}
  - {human: ring_pip, robot: lh_RFJ2, scale: 1.0, offset: 0.0}
  - {human: ring_dip, robot: lh_RFJ1, scale: 1.0, offset: 0.0}
  - {human: little_mcp_abd, robot: lh_LFJ4, scale: 1.0, offset: 0.0}
  - {human: little_mcp_flex, robot: lh_LFJ3, scale: 1.0, offset: 0.0}
  - {human: little_pip, robot: lh_LFJ2, scale: 1.0, offset: 0.0}
  - {human: little_dip, robot: lh_LFJ1, scale: 1.0, offset: 0.0}
collision:  # body groups kept apart by the IK (fingertips vs phalanges)
  min_distance: 0.002
  detection_distance: 0.01
  pairs:
    - [[lh_ffproximal, lh_ffmiddle, lh_ffdistal], [lh_mfproximal, lh_mfmiddle, lh_mfdistal, lh_rfproximal, lh_rfmiddle, lh_rfdistal, lh_lfproximal, lh_lfmiddle, lh_lfdistal, lh_thproximal, lh_thmiddle, lh_thdistal]]
    - [[lh_mfproximal, lh_mfmiddle, lh_mfdistal], [lh_rfproximal, lh_rfmiddle, lh_rfdistal, lh_lfproximal, lh_lfmiddle, lh_lfdistal, lh_thproximal, lh_thmiddle, lh_thdistal]]
    - [[lh_rfproximal, lh_rfmiddle, lh_rfdistal], [lh_lfproximal, lh_lfmiddle, lh_lfdistal, lh_thproximal, lh_thmiddle, lh_thdistal]]
    - [[lh_lfproximal, lh_lfmiddle, lh_lfdistal], [lh_thproximal, lh_thmiddle, lh_thdistal]]
    - [[lh_thdistal, lh_thmiddle], [lh_palm, lh_lfmetacarpal]]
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
