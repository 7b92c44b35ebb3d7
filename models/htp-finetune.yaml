ppo:
  actor_lr: 0.00005
  critic_lr: 0.0005
  critic_warmup_updates: 15
  target_kl: 0.02
# The critic reads the explorable area still unseen (models/README.md, session 45).
critic_global: unseen_area
