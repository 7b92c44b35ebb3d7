# MAPPO for the ANS-Merge baseline: the HTP's fine-tune settings (models/htp-finetune.yaml) on
# the ANS-Merge network, with Neural-SLAM's global-policy learning rate (2.5e-5) for the actor in
# place of the HTP's 5e-5, for the reason in models/ans-merge.yaml.
network:
  architecture: ans-merge
ppo:
  actor_lr: 0.000025
  critic_lr: 0.0005
  critic_warmup_updates: 15
  target_kl: 0.02
