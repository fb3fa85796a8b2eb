# The same sweep on a SLURM cluster (hydra-submitit-launcher): one array task per run.
#   python -m runners.solve -m +experiment=table1 hydra/launcher=slurm hydra.launcher.partition=cpu
# Records land in records_dir (results/records under the submission directory: it must be on a
# file system the compute nodes share); the record keys do not depend on the launcher.
defaults:
  - submitit_slurm
partition: null          # SLURM partition (sbatch --partition); null = the cluster's default
timeout_min: 60          # wall-clock limit of one run [min]; a UR5 run takes seconds, Solo minutes
cpus_per_task: 1         # the solvers are single-threaded (OPENBLAS_NUM_THREADS=1)
mem_gb: 4                # memory per run [GB]
array_parallelism: 64    # at most this many runs of the array at the same time
