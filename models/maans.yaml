# The MAANS baseline's network (MAANS's Spatial-TeamFormer on the team's merged map;
# htp/src/team_former.rs): a CNN to one token per 8 × 8 goal region of each agent's map image,
# spatial and team attention, and a score per region. Its widths are the HTP's (`hidden` 32,
# `heads` 4); it takes the HTP's critic and recipe. The cloning stages of
# deploy/local/train-maans.sh use it at the HTP's cloning learning rate. Rewards: the HTP's,
# plus MAANS's overlap penalty, which its train script turns on.
network:
  architecture: maans
  # The five node features its shipped file was trained on (not the HTP's wide unexplored
  # fraction, which its observation leaves at 0).
  node_features: 5
rewards:
  overlap_per_m2: 0.02
