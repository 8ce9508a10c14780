# PPO on MiniworldSign (3D, first-person pixels) with reward translated from the TextSign source (paper 5.1, Fig. 5/10/11).
# Override any key on the command line as section.key=value, e.g.
#   xvfb-run -a python recipes/ppo_sign.py variant=naive-shaping env.name=MiniworldSignWithTrap seed=1
# The reward translation (nrt) and logger sections are in config_shared.yaml; this file overrides them where it sets them.

variant: ppo-nrt-reward      # ppo | ppo-rm | ppo-nrt-reward | ppo-nrt-rm-reward | naive-shaping (+10 per object, Fig. 11)
seed: 0                      # torch and env seed
threads: null                # torch intra-op threads (null: torch's default, which the CNN uses)
compile: false               # torch.compile the loss module (its backward is the compiled graph's) and the collector's policy

env:
  name: MiniworldSign        # MiniworldSign | MiniworldSignWithTrap (needs a display: run under xvfb-run -a)
  max_steps: 500             # episode limit (truncation) and the max_steps of the task reward
  obs_width: 80              # RGB observation size (Miniworld's default 80 x 60)
  obs_height: 60
  machine_dir: null          # a folder written by `nrt generate` to use instead of the shipped machine

collector:
  frames_per_batch: 2048     # frames per PPO iteration
  total_frames: 500000       # training frames
  num_workers: 1             # >1: a MultiSyncCollector with one env per worker process
  backend: local             # local: Collector / MultiSyncCollector | ray: TorchRL's RayCollector, num_workers remote
                             # collectors with the transforms inside (pip install torchrl-nrt[ray])
  ray_address: null          # ray: an existing cluster's address; null starts a local one of num_workers CPUs

loss:
  gamma: 0.99                # agent discount
  gae_lambda: 0.95
  clip_epsilon: 0.2
  critic_coeff: 0.25
  entropy_coeff: 0.01        # discrete actions: a little entropy keeps exploring
  loss_critic_type: l2
  reward_scale: 1.0          # factor on the training reward (value-target scale)
  reward_norm: false         # true: rewards over the running std of their discounted return (SB3's VecNormalize
                             # norm_reward, unclipped), after reward_scale
  normalize_advantage: true  # standardise the advantages of each mini-batch (false: raw GAE advantages)
  ppo_epochs: 4
  mini_batch_size: 256
  target_kl: null            # a number: stop a batch's passes after a mini-batch whose KL estimate exceeds 1.5x it (SB3's rule)

optim:
  lr: 0.00025
  anneal_lr: true            # linear decay to 0 over the run
  max_grad_norm: 0.5

model:
  channels: [16, 32, 32]     # CNN (kernels 8/4/3, strides 4/2/1, ReLU) on the 3 x 60 x 80 image
  hidden: 256                # the layer after the CNN (the one-hot RM state joins here for ppo-rm variants)

eval:
  first: 20480               # frames before the first evaluation
  interval: 20480            # frames between evaluations after it
  episodes: 3                # deterministic evaluation episodes each time
  sampled_episodes: 10       # >0: also that many episodes with actions sampled from the policy (eval/sampled_*);
                             # here the informative figure early on: a young agent's deterministic policy repeats one
                             # action (measured at 150k frames: 500 x move forward, docs/results/README.md)
  only: false                # true: evaluate the checkpoint of checkpoint.resume (no training); prints the metrics
                             # and writes <run dir>/evaluation.json

checkpoint:
  every: 40960               # frames between checkpoints (0: only at the end)
  resume: null               # path of a checkpoint to resume from
