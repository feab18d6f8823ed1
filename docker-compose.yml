# objectworld on a real MongoDB. Start: OBJECTWORLD_ADMIN_KEY=... docker compose up -d
# Scale workers:            docker compose up -d --scale worker=4
# The scheduler may be scaled too: one replica fires each schedule (a lease in MongoDB).
services:
  mongo:
    image: mongo:7
    restart: unless-stopped
    volumes:
      - mongo-data:/data/db
    healthcheck:
      test: ["CMD", "mongosh", "--quiet", "--eval", "db.adminCommand('ping').ok"]
      interval: 5s
      timeout: 5s
      retries: 20

  api:
    build: .
    image: objectworld:latest
    command: ["objectworld", "api", "--host", "0.0.0.0", "--port", "8000"]
    restart: unless-stopped
    environment: &env
      OBJECTWORLD_ENVIRONMENT: production
      OBJECTWORLD_MONGODB_URI: mongodb://mongo:27017/
      OBJECTWORLD_ADMIN_KEY: ${OBJECTWORLD_ADMIN_KEY:?set OBJECTWORLD_ADMIN_KEY (16+ random characters)}
    ports:
      - "8000:8000"
    depends_on:
      mongo:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz')"]
      interval: 10s
      timeout: 5s
      retries: 10

  worker:
    build: .
    image: objectworld:latest
    command: ["objectworld", "worker"]
    restart: unless-stopped
    environment: *env
    stop_grace_period: 60s  # a worker finishes (or releases) its job on SIGTERM
    depends_on:
      api:
        condition: service_healthy  # the API applies migrations at start

  scheduler:
    build: .
    image: objectworld:latest
    command: ["objectworld", "scheduler"]
    restart: unless-stopped
    environment: *env
    stop_grace_period: 10s
    depends_on:
      api:
        condition: service_healthy

volumes:
  mongo-data:
