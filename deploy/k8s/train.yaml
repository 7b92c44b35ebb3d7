# Training config of the learner (`mantm serve --config`): a `TrainConfig`, unset fields keep
# the official defaults. This is the fine-tuning recipe of the shipped weights
# (models/htp-finetune.yaml), which the learner starts from.
ppo:
  actor_lr: 0.00005
  critic_lr: 0.0005
  critic_warmup_updates: 15
  target_kl: 0.02
critic_global: unseen_area
