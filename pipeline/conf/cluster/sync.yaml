# Everything in this process, in order: for tests and debugging
kind: sync
n_workers: 1
threads_per_worker: 1
address: null
# seconds to wait for the first worker to join
worker_timeout: 60
