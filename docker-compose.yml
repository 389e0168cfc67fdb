# Two hailfleet replicas on one PostgreSQL 16, behind nginx (docs/deployment.md).
#
#   export HAILFLEET_ADMIN_TOKEN=$(python3 -c 'import secrets; print(secrets.token_urlsafe(32))')
#   docker compose up --build          # http://127.0.0.1:8000/dashboard
#   docker compose up --scale hailfleet=4
#
# Needs Docker Compose 2.23.1 or later (the nginx configuration is inline, under `configs`).

services:
  postgres:
    image: postgres:16
    # A replica's host that vanishes is found dead in about 25 s, and its locks released.
    command: postgres -c tcp_keepalives_idle=10 -c tcp_keepalives_interval=5 -c tcp_keepalives_count=3
    environment:
      POSTGRES_USER: hailfleet
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-hailfleet}
      POSTGRES_DB: hailfleet
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U hailfleet -d hailfleet"]
      interval: 2s
      timeout: 5s
      retries: 30
    restart: unless-stopped

  hailfleet:
    build: .
    image: hailfleet:latest
    deploy:
      replicas: 2
    environment:
      HAILFLEET_DATABASE_URL: postgresql+psycopg://hailfleet:${POSTGRES_PASSWORD:-hailfleet}@postgres:5432/hailfleet
      # Every replica must accept the same admin token: no default, it must be set.
      HAILFLEET_ADMIN_TOKEN: ${HAILFLEET_ADMIN_TOKEN:?set HAILFLEET_ADMIN_TOKEN, shared by every replica}
      # Passed on when set in the shell (a read-only token for dashboards); else none.
      HAILFLEET_VIEWER_TOKEN:
    depends_on:
      postgres:
        condition: service_healthy
    restart: unless-stopped

  nginx:
    image: nginx:1.27
    ports:
      - "${HAILFLEET_PORT:-8000}:80"
    configs:
      - source: nginx
        target: /etc/nginx/conf.d/default.conf
    depends_on:
      - hailfleet
    restart: unless-stopped

configs:
  nginx:
    # `$$` is a literal `$` (Compose would interpolate `$name` itself).
    content: |
      map $$http_upgrade $$connection_upgrade {
          default upgrade;
          ''      close;
      }
      server {
          listen 80;
          client_max_body_size 4m;
          # Docker's DNS, asked again every 10 s: every replica's address, round-robin, as
          # replicas come and go (restarts, --scale).
          resolver 127.0.0.11 valid=10s ipv6=off;
          set $$hailfleet hailfleet:8000;
          location / {
              proxy_pass http://$$hailfleet;
              proxy_http_version 1.1;
              proxy_set_header Upgrade $$http_upgrade;
              proxy_set_header Connection $$connection_upgrade;
              proxy_set_header Host $$host;
              proxy_set_header X-Forwarded-For $$proxy_add_x_forwarded_for;
              proxy_set_header X-Forwarded-Proto $$scheme;
              # The WebSockets stay open while the orders and the dashboard stream.
              proxy_read_timeout 1h;
              proxy_send_timeout 1h;
          }
      }

volumes:
  postgres-data:
