# qftlab on Postgres: the backend (migrations, then the web server), one engine, one rig emulator,
# and studies on Dask: a scheduler, workers (`--scale dask-worker=N`) and the study runner.
# Every service is built from the one Dockerfile and runs the same commands as the README.
# First start: `docker compose logs backend` shows the admin password (printed once).
services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: qftlab
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-qftlab-dev-only}
      POSTGRES_DB: qftlab
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U qftlab -d qftlab"]
      interval: 2s
      timeout: 5s
      retries: 30

  backend:
    build: .
    environment:
      DATABASE_URL: postgresql://qftlab:${POSTGRES_PASSWORD:-qftlab-dev-only}@postgres:5432/qftlab
      QFTLAB_HOME: /var/qftlab
      ENVIRONMENT: ${ENVIRONMENT:-dev}
    command: ["sh", "-c", "alembic upgrade head && qftlab serve --no-engine --write-engine-token --host 0.0.0.0 --port 8000"]
    ports:
      - "8000:8000"
    volumes:
      - qftlab-home:/var/qftlab
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health')"]
      interval: 2s
      timeout: 5s
      retries: 60

  rig-emulator:
    build: .
    # the demo rig of `qftlab serve` (qftlab/commands/serve.py: demo_emulator_args, demo_rig_arg):
    # a 200 ms watchdog / measurement timeout, what a non-real-time host can hold
    command: ["qftlab", "rig-emulator", "--host", "0.0.0.0", "--port", "9000", "--watchdog-ms", "200"]
    # SCHED_FIFO for the paced processes where the host allows it (both fall back if not)
    cap_add: [SYS_NICE]
    ulimits:
      rtprio: 90

  engine:
    build: .
    environment:
      QFTLAB_HOME: /var/qftlab
    command: ["qftlab", "engine", "--backend", "http://backend:8000", "--token-file", "/var/qftlab/engine-token",
              "--name", "compose-engine", "--rig", "virtual,emulator=network:rig-emulator:9000+timeout_steps=400",
              "--work-dir", "/var/qftlab/engine"]
    cap_add: [SYS_NICE]
    ulimits:
      rtprio: 90
    volumes:
      - qftlab-home:/var/qftlab
    depends_on:
      backend:
        condition: service_healthy
      rig-emulator:
        condition: service_started

  dask-scheduler:
    build: .
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--no-dashboard"]

  dask-worker:
    build: .
    # one single-threaded worker process per container (the kernel holds the GIL for a whole run)
    command: ["dask", "worker", "tcp://dask-scheduler:8786", "--nthreads", "1", "--no-dashboard"]
    depends_on:
      dask-scheduler:
        condition: service_started

  study-runner:
    build: .
    environment:
      QFTLAB_HOME: /var/qftlab
      QFTLAB_DASK_SCHEDULER: tcp://dask-scheduler:8786
    # the engine token serve --write-engine-token leaves in the shared home (an engine-kind token)
    command: ["qftlab", "study-runner", "--backend", "http://backend:8000", "--token-file",
              "/var/qftlab/engine-token", "--name", "compose-studies"]
    volumes:
      - qftlab-home:/var/qftlab
    depends_on:
      backend:
        condition: service_healthy
      dask-scheduler:
        condition: service_started

volumes:
  pgdata:
  qftlab-home:
