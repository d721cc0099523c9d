# manhattan-mesh, distributed: two API processes, Celery workers, Redis, PostgreSQL.
#
#   MANHATTAN_MESH_API_KEYS=<a key of 16+ chars> docker compose up --build --scale worker=2
#
# The API processes answer on ports 8001 and 8002 (put one load balancer in front in
# production); every process shares the data volume, the database and the broker.
x-service: &service
  build: .
  image: manhattan-mesh
  environment: &environment
    MANHATTAN_MESH_DATABASE_URL: postgresql://manhattan:manhattan@postgres:5432/manhattan
    MANHATTAN_MESH_BROKER_URL: redis://redis:6379/0
    MANHATTAN_MESH_DATA_DIR: /home/manhattan/data
    MANHATTAN_MESH_API_KEYS: ${MANHATTAN_MESH_API_KEYS:?set MANHATTAN_MESH_API_KEYS}
  volumes:
    - data:/home/manhattan/data
  depends_on:
    postgres:
      condition: service_healthy
    redis:
      condition: service_healthy

services:
  api-a:
    <<: *service
    command: serve --host 0.0.0.0 --port 8000
    ports: ["8001:8000"]
  api-b:
    <<: *service
    command: serve --host 0.0.0.0 --port 8000
    ports: ["8002:8000"]
  worker:
    <<: *service
    command: worker --concurrency 2
    healthcheck:
      disable: true
  redis:
    image: redis:7
    command: redis-server --appendonly yes
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: manhattan
      POSTGRES_PASSWORD: manhattan
      POSTGRES_DB: manhattan
    volumes:
      - postgres:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "manhattan"]
      interval: 5s

volumes:
  data:
  postgres:
