# SAC on a sparse MuJoCo target with reward translated from the NChain-F source (paper 5.2, Fig. 14).
# Override any key on the command line as section.key=value, e.g.
#   python recipes/sac_ant.py variant=sac env.name=SparseHalfCheetah collector.total_frames=200000 seed=1

variant: sac-nrt-reward      # sac (sparse reward only) | sac-nrt-reward (reward + translated δ, Eq. 3)
seed: 0                      # torch and env seed
threads: 1                   # torch intra-op threads (null: torch's default); 1 is the fastest measured here (docs/benchmarks.md)

env:
  name: SparseAnt            # SparseAnt | SparseHalfCheetah | SparseHopper | SparseCheetahDMC
  max_steps: 1000            # episode limit (truncation)
  control_penalty: true      # add the control cost to the sparse reward every step
  checkpoints: null          # null: the env's defaults (torchrl_nrt/envs/mujoco.py; HalfCheetah 1,3,5,7); else four
                             # x positions, e.g. [2,4,6,8] for the paper's A.3 spacing
  goal: null                 # null: the env's default goal x
  machine_dir: null          # a folder written by `nrt generate` (machine.rm + labeler.json) to use instead
                             # of the shipped machine; null: the shipped one

nrt:
  source: null               # a shipped source artifact (torchrl_nrt.envs.load_source) or a path to one; null: the
                             # env's paired source (torchrl_nrt.envs.paired_source), NChain-F for every MuJoCo target
  shaping: auto              # auto: progress on machines without cycles, paper on machines with cycles (docs/shaping_study.md)
                             # progress: offset, span = fraction x task reward, γ_R = 1, progress kept | paper: Eq. 7 as printed
  gamma: null                # shaping discount γ_R; null: 1 for progress (the agent's γ on cyclic machines), the source's γ for paper
  fraction: 0.5              # progress: the potentials' span as a share of the task reward
  failure: 0.1               # progress: a step the env terminates outside the machine's terminal states
                             # (a robot falling) or a step into a failing terminal state (the trap) pays
                             # -failure x the task reward (0: off)
  terminal_potential: null   # keep: an episode's end keeps φ(u') | zero: φ = 0 on termination (Eq. 7);
                             # null: keep for progress, zero for paper
  scale: 1.0                 # factor on the translated potentials
  approximate: false         # allow an approximate machine match when no exact one exists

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
  tau: 0.005                 # soft target update rate (SoftUpdate)
  utd_ratio: 1.0             # gradient steps per collected frame

optim:
  lr: 0.0003                 # Adam, actor, Q networks and temperature
  max_grad_norm: 0.0         # >0: clip the gradient norm

model:
  hidden: [256, 256]         # MLP sizes of actor and Q networks (ReLU)
  default_scale: 1.0         # actor scale = biased softplus with this value at 0
  scale_lb: 0.0001           # lower bound of the actor scale

eval:
  interval: 25000            # frames between evaluations
  episodes: 3                # deterministic evaluation episodes each time
  sampled_episodes: 0        # >0: also that many episodes with actions sampled from the policy (eval/sampled_*)
  only: false                # true: evaluate the checkpoint of checkpoint.resume (no training); prints the metrics
                             # and writes <run dir>/evaluation.json

logger:
  backend: wandb             # wandb (offline: no account, no network) | csv | tensorboard | "" (none)
  project: torchrl_nrt
  tag: ""                    # appended to the variant in result rows ("ppo-nrt-reward/TAG"): names a study setting
  exp_name: null             # null: <env>-<variant>-s<seed>
  dir: outputs               # logs, checkpoints and results.jsonl go under <dir>/<exp_name>/

checkpoint:
  every: 100000              # frames between checkpoints (0: only at the end)
  buffer: false              # also store the replay buffer (up to buffer.size frames: large); false: a resume
                             # refills it with init_random_frames of random actions
  resume: null               # path of a checkpoint to resume from
