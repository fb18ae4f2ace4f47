# A LocalCluster of worker processes, one thread each (the kernels release no GIL-bound work)
kind: local
n_workers: 2
threads_per_worker: 1
address: null
