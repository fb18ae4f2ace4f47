# An existing Dask scheduler: cluster=address cluster.address=tcp://HOST:PORT
kind: address
n_workers: null
threads_per_worker: 1
address: ???
