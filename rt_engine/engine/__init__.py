"""The engine proper: executor, paced loop process, worker, backend client, spill/resume."""
