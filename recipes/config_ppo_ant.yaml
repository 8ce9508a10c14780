# PPO on a sparse MuJoCo target with reward translated from the NChain-F source (paper 5.2, Fig. 7/13).
# Override any key on the command line as section.key=value, e.g.
#   python recipes/ppo_ant.py variant=ppo env.name=SparseHalfCheetah collector.total_frames=200000 seed=1

variant: ppo-nrt-reward      # ppo | ppo-rm | ppo-nrt-reward | ppo-nrt-rm-reward (the paper's ablation)
seed: 0                      # torch and env seed
threads: 1                   # torch intra-op threads (null: torch's default); 1 is the fastest measured here (docs/benchmarks.md)
compile: true                # torch.compile the loss's forward and backward, and the collector's policy (compiled in the first iteration)

env:
  name: SparseAnt            # SparseAnt | SparseHalfCheetah | SparseHopper | SparseCheetahDMC
  max_steps: 1000            # episode limit (truncation)
  num_envs: 8                # copies of the task stepped together in one process (frames_per_batch / num_envs steps each)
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
  frames_per_batch: 2048     # frames per PPO iteration
  total_frames: 1000000      # training frames
  num_workers: 1             # >1: a MultiSyncCollector with one env per worker process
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
  normalize_advantage: true  # standardise the advantages of each mini-batch (false: raw GAE advantages)
  ppo_epochs: 10
  mini_batch_size: 64

optim:
  lr: 0.0003
  anneal_lr: true            # linear decay to 0 over the run
  max_grad_norm: 0.5

model:
  hidden: [64, 64]           # MLP sizes of actor and critic (tanh)

eval:
  first: 10240               # frames before the first evaluation (an early readout)
  interval: 51200            # frames between evaluations after it
  episodes: 10               # deterministic evaluation episodes each time (played at once, one env copy each)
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
  every: 102400              # frames between checkpoints (0: only at the end)
  resume: null               # path of a checkpoint to resume from
