# MAPPO for the NCM baseline: the HTP's fine-tune settings (models/htp-finetune.yaml) on the NCM
# network, so both learned planners train with the same budget, batch and learning rates.
network:
  architecture: ncm
ppo:
  actor_lr: 0.00005
  critic_lr: 0.0005
  critic_warmup_updates: 15
  target_kl: 0.02
