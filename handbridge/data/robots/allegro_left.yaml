# Allegro Hand V3 (left): retargeting config. Units: m, rad, s, Hz.
# Generated from the model's geometry at the neutral pose and the median real hand of
# ../shared/data (scale = mean robot/human finger length over index, middle, ring; the
# translation puts the human MCP row on the robot's finger bases), then kept by hand.
name: allegro_left
display_name: Allegro Hand V3 (left)
kind: hand
robot: {menagerie: wonik_allegro, side: left}
palm_body: palm
default_method: fingertip
fingertips:  # human finger -> robot site (added at body/pos: the model has no tip sites)
  thumb: {site: th_tip_site, body: th_tip, pos: [0, 0, 0.043]}
  index: {site: ff_tip_site, body: ff_tip, pos: [0, 0, 0.029]}
  middle: {site: mf_tip_site, body: mf_tip, pos: [0, 0, 0.029]}
  ring: {site: rf_tip_site, body: rf_tip, pos: [0, 0, 0.029]}
scaling:  # p_palm = rotation @ (scale * p_hand) + translation
  scale: 1.438
  rotation:
    - [-1, 0, 0]
    - [0, -1, 0]
    - [0, 0, 1]
  translation: [-0.0043, 0.0028, -0.1201]
  finger_scales:  # robot finger length / (scale * human finger length), about each base
    index: 1.056
    middle: 0.905
    ring: 1.04
    thumb: 0.7  # fitted, as allegro_right.yaml (the thumb sits lower than the human CMC maps to)
joint_map:  # q[robot] = scale * angle[human] + offset, clamped (signs from the model)
  - {human: thumb_cmc_flex, robot: thj0, scale: 1.0, offset: 0.263}
  - {human: thumb_cmc_abd, robot: thj1, scale: 1.0, offset: 0.0}
  - {human: thumb_mcp, robot: thj2, scale: -1.0, offset: 0.0}
  - {human: thumb_ip, robot: thj3, scale: -1.0, offset: 0.0}
  - {human: index_mcp_abd, robot: ffj0, scale: 1.0, offset: 0.0}
  - {human: index_mcp_flex, robot: ffj1, scale: 1.0, offset: 0.0}
  - {human: index_pip, robot: ffj2, scale: 1.0, offset: 0.0}
  - {human: index_dip, robot: ffj3, scale: 1.0, offset: 0.0}
  - {human: middle_mcp_abd, robot: mfj0, scale: 1.0, offset: 0.0}
  - {human: middle_mcp_flex, robot: mfj1, scale: 1.0, offset: 0.0}
  - {human: middle_pip, robot: mfj2, scale: 1.0, offset: 0.0}
  - {human: middle_dip, robot: mfj3, scale: 1.0, offset: 0.0}
  - {human: ring_mcp_abd, robot: rfj0, scale: 1.0, offset: 0.0}
  - {human: ring_mcp_flex, robot: rfj1, scale: 1.0, offset: 0.0}
  - {human: ring_pip, robot: rfj2, scale: 1.0, offset: 0.0}
  - {human: ring_dip, robot: rfj3, scale: 1.0, offset: 0.0}
collision:  # body groups kept apart by the IK (fingertips vs phalanges)
  min_distance: 0.002
  detection_distance: 0.01
  pairs:
    - [[ff_proximal, ff_medial, ff_distal, ff_tip], [mf_proximal, mf_medial, mf_distal, mf_tip, rf_proximal, rf_medial, rf_distal, rf_tip, th_proximal, th_medial, th_distal, th_tip]]
    - [[mf_proximal, mf_medial, mf_distal, mf_tip], [rf_proximal, rf_medial, rf_distal, rf_tip, th_proximal, th_medial, th_distal, th_tip]]
    - [[rf_proximal, rf_medial, rf_distal, rf_tip], [th_proximal, th_medial, th_distal, th_tip]]
    - [[th_tip, th_distal, th_medial, ff_tip, mf_tip, rf_tip], [palm]]
ik:
  # Up to 8 iterations (most warm-started frames stop after 1-3: no tip improving by
  # 0.1 mm); a step that overshoots is retried with a quarter of the trust region.
  max_iterations: 8
  overshoot_shrink: 0.25
  tip_loss_delta: 0.02  # Huber: an unreachable tip does not pull the others off theirs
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
