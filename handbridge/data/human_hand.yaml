# The human hand model's defaults (handbridge.hand; read by handbridge.hand.load_hand_config).
# Segment lengths and the palm follow from hand_length through the ratio table of
# Buchholz, Armstrong & Goldstein (1992) in handbridge/hand/anthropometry.py.
# Units: metres; angles in degrees. Signs: flexion positive toward the palm; finger
# abduction positive toward the thumb; thumb_cmc_abd positive out of the palm plane toward
# the palm side; thumb_cmc_flex positive toward the little-finger MCP.

side: right            # right | left (the mirror image)
hand_length: 0.18      # wrist to the tip of the extended middle finger [m]
coupling: 0.6666666666666666  # K in dip = K * pip (thumb: ip = K * mcp); one value or five

# Joint ranges of motion [deg] (sources in anthropometry.py: Hume et al. 1990, Cobos et
# al. 2008). The coupled joints (*_dip, thumb_ip) follow K x the joint before them and are
# not listed.
joint_ranges_deg:
  thumb_cmc_abd: [-10, 80]
  thumb_cmc_flex: [-20, 55]
  thumb_mcp: [0, 60]
  index_mcp_abd: [-20, 20]
  index_mcp_flex: [-25, 95]
  index_pip: [0, 105]
  middle_mcp_abd: [-15, 15]
  middle_mcp_flex: [-25, 95]
  middle_pip: [0, 105]
  ring_mcp_abd: [-20, 15]
  ring_mcp_flex: [-25, 95]
  ring_pip: [0, 105]
  little_mcp_abd: [-30, 15]
  little_mcp_flex: [-25, 95]
  little_pip: [0, 105]
