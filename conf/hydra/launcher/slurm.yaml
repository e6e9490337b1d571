# @package hydra.launcher
# Sweep members as SLURM jobs (submitit): `-m hydra/launcher=slurm hydra.launcher.partition=gpu`.
# A member that trains with DDP over a node's GPUs needs tasks_per_node = gpus_per_node =
# trainer.devices (Lightning reads SLURM's task variables).
defaults:
  - submitit_slurm
timeout_min: 240
nodes: 1
gpus_per_node: 1
tasks_per_node: 1
cpus_per_task: 8
mem_gb: 64
