# PPO on a sparse MuJoCo target with reward translated from the NChain-F source (paper 5.2, Fig. 7/13).
# Override any key on the command line as section.key=value, e.g.
#   python recipes/ppo_ant.py variant=ppo env.name=SparseHalfCheetah collector.total_frames=200000 seed=1
# The reward translation (nrt) and logger sections are in config_shared.yaml; this file overrides them where it sets them.

variant: ppo-nrt-reward      # ppo | ppo-rm | ppo-nrt-reward | ppo-nrt-rm-reward (the paper's ablation)
seed: 0                      # torch and env seed
threads: 1                   # torch intra-op threads (null: torch's default); 1 is the fastest measured here (docs/benchmarks.md)
compile: true                # torch.compile the loss module (its backward is the compiled graph's) and the collector's policy (compiled in the first iteration)

env:
  name: SparseAnt            # SparseAnt | SparseHalfCheetah | SparseHopper | SparseCheetahDMC
  max_steps: 1000            # episode limit (truncation)
  num_envs: 8                # copies of the task stepped together (frames_per_batch / num_envs steps each), in all: split over collector.num_workers
  control_penalty: true      # add the control cost to the sparse reward every step
  contact_forces: true       # SparseAnt: Ant-v5's 78 contact forces in the observation (false: its 27 positions and
                             # velocities only); what the agent sees, not the task; tasks.SparseAnt below sets false
  checkpoints: null          # null: the env's defaults (torchrl_nrt/envs/mujoco.py; HalfCheetah 1,3,5,7; Ant 0.5,1,...,4); else increasing
                             # x positions, e.g. [2,4,6,8] for the paper's A.3 spacing; another count than
                             # four gives a chain machine with that many checkpoints (translated as usual)
  goal: null                 # null: the env's default goal x
  machine_dir: null          # a folder written by `nrt generate` (machine.rm + labeler.json) to use instead
                             # of the shipped machine; null: the shipped one

collector:
  frames_per_batch: 2048     # frames per PPO iteration
  total_frames: 1000000      # training frames
  num_workers: 2             # >1: a MultiSyncCollector of that many processes, env.num_envs copies split over them
                             # (2: both cores of a 2-core machine step the copies; 1: one process, docs/benchmarks.md)
  backend: local             # local: Collector / MultiSyncCollector | ray: TorchRL's RayCollector, num_workers remote
                             # collectors with the transforms inside (pip install torchrl-nrt[ray])
  ray_address: null          # ray: an existing cluster's address; null starts a local one of num_workers CPUs

loss:
  gamma: 0.99                # agent discount
  gae_lambda: 0.95
  clip_epsilon: 0.2
  critic_coeff: 0.25
  entropy_coeff: 0.0
  loss_critic_type: l2
  reward_scale: 1.0          # factor on the training reward (value-target scale)
  reward_norm: false         # true: rewards over the running std of their discounted return (SB3's VecNormalize
                             # norm_reward, unclipped), after reward_scale
  normalize_advantage: true  # standardise the advantages of each mini-batch (false: raw GAE advantages)
  ppo_epochs: 10
  mini_batch_size: 64
  target_kl: null            # a number: stop a batch's passes after a mini-batch whose KL estimate exceeds 1.5x it (SB3's rule)

optim:
  lr: 0.0003
  anneal_lr: true            # linear decay to 0 over the run
  max_grad_norm: 0.5

model:
  hidden: [64, 64]           # MLP sizes of actor and critic (tanh)
  default_scale: 1.0         # the actor's initial scale: a biased softplus with this value at 0 (before the tanh)
  scale: state               # state: the MLP outputs the scale too | independent: one learned log-scale per action
                             # entry, whatever the state (SB3's and TorchRL's MuJoCo PPO policies)
  obs_norm: fixed            # fixed: standardised in the env by the statistics of 1,000 random-action steps |
                             # running: by statistics that start there and merge every collected batch (in the networks)

eval:
  first: 10240               # frames before the first evaluation (an early readout)
  interval: 51200            # frames between evaluations after it
  episodes: 10               # deterministic evaluation episodes each time (played at once, one env copy each)
  sampled_episodes: 0        # >0: also that many episodes with actions sampled from the policy (eval/sampled_*)
  only: false                # true: evaluate the checkpoint of checkpoint.resume (no training); prints the metrics
                             # and writes <run dir>/evaluation.json

checkpoint:
  every: 102400              # frames between checkpoints (0: only at the end)
  resume: null               # path of a checkpoint to resume from

tasks:                       # per-task settings over the ones above, for that env.name (the command line still wins);
  SparseAnt:                 # why these values: docs/results/README.md (sparse Ant, one factor at a time)
    env:
      contact_forces: false  # the 27 positions and velocities only
    loss:
      clip_epsilon: 0.1
    model:
      default_scale: 0.5
  SparseHopper:              # why: docs/results/README.md (sparse Hopper with PPO on the reworked loop)
    loss:
      entropy_coeff: 0.01
    nrt:
      failure: 0.3           # a fall pays -0.3 x the task reward
