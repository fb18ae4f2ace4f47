# An existing Dask scheduler: cluster=address cluster.address=tcp://HOST:PORT
kind: address
n_workers: null
threads_per_worker: 1
address: ???
# seconds to wait for the first worker to join
worker_timeout: 60
