# MAPPO for the MAANS baseline: the HTP's fine-tune settings (models/htp-finetune.yaml) on the
# MAANS network, with the actor learning rate of MAANS's train script (2.5e-5; it gives the
# critic the same, but ours is the HTP's graph critic and keeps the HTP's rate), and MAANS's
# overlap penalty on.
network:
  architecture: maans
rewards:
  overlap_per_m2: 0.02
ppo:
  actor_lr: 0.000025
  critic_lr: 0.0005
  critic_warmup_updates: 15
  target_kl: 0.02
