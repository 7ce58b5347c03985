# CPU-sized preset (models/diffusion.py COMPACT); drop these overrides for the published sizes.
name: diffusion
overrides:
  down_dims: [128, 256]
  diffusion_step_embed_dim: 64
  num_inference_steps: 2
  prediction_type: sample  # fits far faster than epsilon on CPU budgets (models/diffusion.py COMPACT)
  n_action_steps: 6  # replan every 6 steps; needs demos that go on after success (models/diffusion.py COMPACT)
