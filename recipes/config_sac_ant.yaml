# SAC on a sparse MuJoCo target with reward translated from the NChain-F source (paper 5.2, Fig. 14).
# Override any key on the command line as section.key=value, e.g.
#   python recipes/sac_ant.py variant=sac env.name=SparseHalfCheetah collector.total_frames=200000 seed=1
# The reward translation (nrt) and logger sections are in config_shared.yaml; this file overrides them where it sets them.

variant: sac-nrt-reward      # sac (sparse reward only) | sac-nrt-reward (reward + translated δ, Eq. 3) |
                             # sac-crm | sac-nrt-crm (the same two with counterfactual replay; actor and critic
                             # see the RM state; buffer.batch_size stored steps, each replayed from every
                             # non-terminal RM state)
seed: 0                      # torch and env seed
threads: 1                   # torch intra-op threads (null: torch's default); 1 is the fastest measured here (docs/benchmarks.md)
compile: true                # torch.compile the collector's policy (the loss stays eager: compiled, it measured slower; docs/benchmarks.md)

env:
  name: SparseAnt            # SparseAnt | SparseHalfCheetah | SparseHopper | SparseCheetahDMC
  max_steps: 1000            # episode limit (truncation)
  control_penalty: true      # add the control cost to the sparse reward every step
  contact_forces: true       # SparseAnt: Ant-v5's 78 contact forces in the observation (false: its 27 positions and
                             # velocities only); what the agent sees, not the task
  checkpoints: null          # null: the env's defaults (torchrl_nrt/envs/mujoco.py; HalfCheetah 1,3,5,7; Ant 0.5,1,...,4); else increasing
                             # x positions, e.g. [2,4,6,8] for the paper's A.3 spacing; another count than
                             # four gives a chain machine with that many checkpoints (translated as usual)
  goal: null                 # null: the env's default goal x
  machine_dir: null          # a folder written by `nrt generate` (machine.rm + labeler.json) to use instead
                             # of the shipped machine; null: the shipped one

collector:
  frames_per_batch: 1000     # frames per collection
  total_frames: 1000000      # training frames
  init_random_frames: 10000  # uniformly random actions first (they fill the buffer); no updates before
  num_workers: 1             # >1: a MultiSyncCollector with one env per worker process
  backend: local             # local: Collector / MultiSyncCollector | ray: TorchRL's RayCollector, num_workers remote
                             # collectors with the transforms inside (pip install torchrl-nrt[ray])
  ray_address: null          # ray: an existing cluster's address; null starts a local one of num_workers CPUs

buffer:
  size: 1000000              # replay buffer capacity (frames)
  batch_size: 256

loss:
  gamma: 0.99                # agent discount
  loss_function: l2          # Q loss: l2 | smooth_l1
  alpha_init: 1.0            # initial entropy temperature (learned, target entropy -dim(A))
  tau: 0.005                 # soft update rate of the delayed Q networks (Polyak averaging)
  utd_ratio: 1.0             # gradient steps per collected frame
  reward_scale: 1.0          # factor on the training reward (value-target scale): each sampled batch's, in the Q targets
  entropy_backup: true       # the Q targets include SAC's -alpha log pi(a'|s') term; false: the entropy enters the
                             # actor's loss only (no entropy reward in the values)

optim:
  lr: 0.0003                 # Adam, actor, Q networks and temperature
  max_grad_norm: 0.0         # >0: clip the gradient norm

model:
  hidden: [256, 256]         # MLP sizes of actor and Q networks (ReLU)
  q_layer_norm: false        # true: a LayerNorm after each hidden linear layer of the Q networks (before the ReLU)
  default_scale: 1.0         # actor scale = biased softplus with this value at 0
  scale_lb: 0.0001           # lower bound of the actor scale

eval:
  interval: 25000            # frames between evaluations
  episodes: 10               # deterministic evaluation episodes each time (played at once, one env copy each)
  sampled_episodes: 0        # >0: also that many episodes with actions sampled from the policy (eval/sampled_*)
  actor_ema: 0.0             # >0: evaluate (and checkpoint) an exponential moving average of the actor's parameters,
                             # moved this fraction towards the actor after each gradient step (e.g. 0.001); the
                             # actor itself still collects, and is evaluated beside it (eval/actor_*, the
                             # deterministic episodes, on a twin of the evaluation env); 0: evaluate the actor
  only: false                # true: evaluate the checkpoint of checkpoint.resume (no training); prints the metrics
                             # and writes <run dir>/evaluation.json

checkpoint:
  every: 100000              # frames between checkpoints (0: only at the end)
  buffer: false              # also store the replay buffer (up to buffer.size frames: large); false: a resume
                             # refills it with init_random_frames of random actions
  resume: null               # path of a checkpoint to resume from
