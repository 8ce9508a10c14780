# DQN on NChain-9 with reward translated from the NChain-5 source (paper A.4.1, Fig. 9).
# Override any key on the command line as section.key=value, e.g.
#   python recipes/dqn_nchain.py variant=dqn seed=1 collector.total_frames=50000 logger.backend=csv
# The reward translation (nrt) and logger sections are in config_shared.yaml; this file overrides them where it sets them.

variant: dqn-nrt-reward      # dqn (the task's reward only) | dqn-nrt-reward (reward + translated δ, Eq. 3) | dqn-crm | dqn-nrt-crm
                             # (the same two, each sampled step replayed from every RM state: counterfactual experiences)
seed: 0                      # torch seed (the chain's dynamics are deterministic)
threads: 1                   # torch intra-op threads (null: torch's default); 1 is the fastest measured here (docs/benchmarks.md)

env:
  name: NChain-9             # the target: NChain-9 (or NChain-5, the source task itself)
  max_steps: 50              # episode limit (truncation) and the denominator of the reward 1 - used/max
  num_envs: 8                # envs of the batched tensor env the collector steps
  machine_dir: null          # a folder written by `nrt generate` (machine.rm + labeler.json) to use instead
                             # of the shipped machine; null: the shipped one

nrt:                         # the rest of the section: config_shared.yaml
  source: NChain-5           # the shipped source artifact (torchrl_nrt.envs.load_source; made by
                             # recipes/train_source.py --env NChain-5), or a path to a .json artifact
  shaping: progress          # progress (γ_R = the agent's γ on this cyclic machine): fastest with the RM state observed
                             # (model.rm_observation); paper: Eq. 7 as printed (the paper-faithful setting);
                             # auto: progress on machines without cycles, paper on machines with cycles — use auto
                             # (or paper) with model.rm_observation=false: progress then collapses (docs/shaping_study.md §4)

collector:
  frames_per_batch: 32       # frames per collection (env.num_envs envs x 4 steps)
  total_frames: 60000        # training frames
  init_random_frames: 1024   # uniformly random actions first (they fill the buffer)
  num_workers: 1             # >1: a MultiSyncCollector with one batched env per worker process (it runs, and ε
                             # reaches the workers with the weights), but the env is already vectorised in tensor
                             # ops, so workers only add process overhead here: keep 1 and raise env.num_envs instead
  backend: local             # local: Collector / MultiSyncCollector | ray: TorchRL's RayCollector, num_workers remote
                             # collectors with the transforms inside (pip install torchrl-nrt[ray])
  ray_address: null          # ray: an existing cluster's address; null starts a local one of num_workers CPUs

exploration:
  eps_init: 1.0              # ε-greedy: ε anneals linearly from eps_init to eps_end
  eps_end: 0.05
  annealing_frames: 10000    # frames over which ε anneals

buffer:
  size: 50000                # replay buffer capacity (frames)
  batch_size: 128

loss:
  gamma: 0.99                # agent discount
  loss_function: l2          # l2 | smooth_l1
  double_dqn: false
  num_updates: 4             # gradient steps per collected batch
  tau: 0.005                 # soft target update rate (SoftUpdate), used when hard_update_interval is 0
  hard_update_interval: 0    # >0: copy the online net to the target every that many updates (HardUpdate)

optim:
  lr: 0.0005
  max_grad_norm: 10.0

model:
  hidden: [64, 64]           # MLP sizes of the Q network (ReLU)
  rm_observation: true       # also feed the RM state one-hot to the Q network: the shaped reward depends on the RM
                             # state, which the position alone does not give (false: the paper's setup)

eval:
  interval: 1000             # frames between evaluations
  episodes: 4                # greedy episodes each time, one per eval env (the chain and the greedy policy are
                             # deterministic, so they coincide: each evaluation's success is 0 or 1)
  only: false                # true: evaluate the checkpoint of checkpoint.resume (no training); prints the metrics
                             # and writes <run dir>/evaluation.json

checkpoint:
  every: 10000               # frames between checkpoints (0: only at the end)
  buffer: true               # store the replay buffer in the checkpoint (small here), so a resume continues exactly
  resume: null               # path of a checkpoint to resume from
