# A LocalCluster of worker processes, one thread each (the kernels release no GIL-bound work)
kind: local
n_workers: 2
threads_per_worker: 1
address: null
# seconds to wait for the first worker to join
worker_timeout: 60
