"""Running studies on Dask distributed (outside the pure core): the worker-side tasks
(`tasks`), the cluster connection (`cluster`), the batch scheduler (`runner`) and the study-runner
service that claims studies from the backend and stores their cases (`service`)."""
