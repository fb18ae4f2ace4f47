# dask-jobqueue SLURMCluster: n_workers jobs of one single-threaded worker each
kind: slurm
n_workers: 4
threads_per_worker: 1
address: null
queue: null
account: null
memory: 2GiB
walltime: "01:00:00"
job_extra_directives: []
# seconds to wait for the first worker (a batch queue may take a while)
worker_timeout: 600
