# The ANS-Merge baseline's network (Active Neural SLAM's global policy on the team's merged map;
# htp/src/map_policy.rs): a CNN over each agent's map image choosing one of 8 × 8 goal regions.
# Its sizes are constants of the network; it takes the HTP's critic, rewards and recipe. The
# cloning stages of deploy/local/train-ans-merge.sh use it, with a fifth of the HTP's cloning
# learning rate: at 5e-4, Adam's steps on the 1,024-wide linear layer made the policy
# deterministic within 20 steps (entropy 0.02 of 4.16 after cloning 4 episodes), where 1e-4 and
# 2e-4 clone 16 episodes to the same loss (2.58, 2.52) with entropy 2.5.
network:
  architecture: ans-merge
  # The five node features its shipped file was trained on (not the HTP's wide unexplored
  # fraction, which its observation leaves at 0).
  node_features: 5
ppo:
  actor_lr: 0.0001
