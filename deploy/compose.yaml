# Two replicas of the service behind one port, sharing Redis (job store and queue) and a data volume
# (job inputs and results). Run: docker compose -f deploy/compose.yaml up --build
name: speech-gesture-gan

services:
  redis:
    image: redis:7-alpine
    command: ["redis-server", "--appendonly", "yes"]  # jobs survive a Redis restart
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10

  gesture:
    build:
      context: ..
      dockerfile: Dockerfile
    image: speech-gesture-gan:latest
    deploy:
      replicas: 2
    environment:
      GESTURE_JOBS_URL: redis://redis:6379/0
      GESTURE_DATA_DIR: /var/lib/gesture
      GESTURE_JOB_WORKERS: "1"
      GESTURE_WORKERS: "2"
    volumes:
      - gesture-data:/var/lib/gesture
    ports:
      - "8000-8001:8000"
    depends_on:
      redis:
        condition: service_healthy
    stop_grace_period: 40s  # GESTURE_SHUTDOWN_GRACE_SECONDS (30) plus margin

volumes:
  redis-data:
  gesture-data:
