# The sections every recipe shares: the reward translation (nrt) and the logger. Each recipe's
# config_<recipe>.yaml is merged on top of this file (utils_common.load_config), so a key set here
# holds for every recipe unless its own file sets it; the command line overrides both
# (section.key=value, e.g. nrt.failure=0.2 logger.backend=csv).

nrt:
  source: null               # a shipped source artifact (torchrl_nrt.envs.load_source) or a path to a .json one;
                             # null: the env's paired source (torchrl_nrt.envs.paired_source): NChain-F for every
                             # MuJoCo target, TextSign for MiniworldSign, SignWithTrap for MiniworldSignWithTrap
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

logger:
  backend: wandb             # wandb (offline: no account, no network) | csv | tensorboard | "" (none)
  project: torchrl_nrt
  tag: ""                    # appended to the variant in result rows ("ppo-nrt-reward/TAG"): names a study setting
  exp_name: null             # null: <env>-<variant>-s<seed>
  dir: outputs               # logs, checkpoints and results.jsonl go under <dir>/<exp_name>/
