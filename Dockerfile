# One image for every service of docker-compose.yml (backend, engine, rig emulator).
FROM python:3.11-slim
WORKDIR /app
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 QFTLAB_HOME=/var/qftlab
COPY requirements.lock ./
RUN pip install -r requirements.lock
COPY . .
RUN pip install --no-deps -e . && mkdir -p /var/qftlab
EXPOSE 8000
CMD ["qftlab", "serve", "--host", "0.0.0.0", "--port", "8000"]
