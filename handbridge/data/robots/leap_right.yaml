# LEAP Hand (right): retargeting config. Units: m, rad, s, Hz.
# Generated from the model's geometry at the neutral pose and the median real hand of
# ../shared/data (scale = mean robot/human finger length over index, middle, ring; the
# translation puts the human MCP row on the robot's finger bases), then kept by hand.
name: leap_right
display_name: LEAP Hand (right)
kind: hand
robot: {menagerie: leap_hand, side: right}
palm_body: palm
default_method: fingertip
fingertips:  # human finger -> robot site (added at body/pos: the model has no tip sites)
  thumb: {site: th_tip_site, body: th_ds, pos: [0, -0.05, -0.0145]}
  index: {site: if_tip_site, body: if_ds, pos: [0, -0.038, 0.0145]}
  middle: {site: mf_tip_site, body: mf_ds, pos: [0, -0.038, 0.0145]}
  ring: {site: rf_tip_site, body: rf_ds, pos: [0, -0.038, 0.0145]}
scaling:  # p_palm = rotation @ (scale * p_hand) + translation
  scale: 1.517
  rotation:
    - [0, 0, 1]
    - [0, 1, 0]
    - [-1, 0, 0]
  translation: [-0.1502, -0.0254, -0.0141]
  finger_scales:  # robot finger length / (scale * human finger length), about each base
    index: 1.056
    middle: 0.905
    ring: 1.04
    thumb: 0.85  # robot thumb, first joint to tip, over the scaled human CMC-to-tip chain
joint_map:  # q[robot] = scale * angle[human] + offset, clamped (signs from the model)
  - {human: thumb_cmc_abd, robot: th_cmc, scale: 1.0, offset: 0.0}
  - {human: thumb_cmc_flex, robot: th_axl, scale: -1.0, offset: 0.0}
  - {human: thumb_mcp, robot: th_mcp, scale: -1.0, offset: 0.0}
  - {human: thumb_ip, robot: th_ipl, scale: -1.0, offset: 0.0}
  - {human: index_mcp_abd, robot: if_rot, scale: -1.0, offset: 0.0}
  - {human: index_mcp_flex, robot: if_mcp, scale: 1.0, offset: 0.0}
  - {human: index_pip, robot: if_pip, scale: 1.0, offset: 0.0}
  - {human: index_dip, robot: if_dip, scale: 1.0, offset: 0.0}
  - {human: middle_mcp_abd, robot: mf_rot, scale: -1.0, offset: 0.0}
  - {human: middle_mcp_flex, robot: mf_mcp, scale: 1.0, offset: 0.0}
  - {human: middle_pip, robot: mf_pip, scale: 1.0, offset: 0.0}
  - {human: middle_dip, robot: mf_dip, scale: 1.0, offset: 0.0}
  - {human: ring_mcp_abd, robot: rf_rot, scale: -1.0, offset: 0.0}
  - {human: ring_mcp_flex, robot: rf_mcp, scale: 1.0, offset: 0.0}
  - {human: ring_pip, robot: rf_pip, scale: 1.0, offset: 0.0}
  - {human: ring_dip, robot: rf_dip, scale: 1.0, offset: 0.0}
collision:  # body groups kept apart by the IK (fingertips vs phalanges)
  min_distance: 0.001  # clearance kept between guarded pairs (LEAP's boxes sit close)
  detection_distance: 0.004  # LEAP boxes sit close: 6 mm keeps ~20 pairs active per step
  all_pairs: true  # LEAP phalanges also touch the palm and neighbouring knuckles
  pairs:
    - [[if_px, if_md, if_ds], [mf_px, mf_md, mf_ds, rf_px, rf_md, rf_ds, th_px, th_ds]]
    - [[mf_px, mf_md, mf_ds], [rf_px, rf_md, rf_ds, th_px, th_ds]]
    - [[rf_px, rf_md, rf_ds], [th_px, th_ds]]
    - [[th_ds, th_px], [palm]]
    - [[if_bs], [if_md, if_ds]]
    - [[mf_bs], [mf_md, mf_ds]]
    - [[rf_bs], [rf_md, rf_ds]]
ik:
  max_iterations: 3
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
