# The hailfleet dispatcher service.
#
#   docker build -t hailfleet .
#   docker run -p 8000:8000 -v hailfleet-data:/data -e HAILFLEET_ADMIN_TOKEN=... hailfleet
#
# Data lives in the /data volume (SQLite by default); set HAILFLEET_DATABASE_URL to a
# postgresql+psycopg:// URL to use PostgreSQL instead.  Migrations run at start-up.  Arguments
# after the image name are appended to the command, e.g. `--workers 2` (PostgreSQL only: SQLite
# serialises writers).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_ROOT_USER_ACTION=ignore

WORKDIR /app

# Dependencies first, pinned with their hashes by requirements.lock (`make lock` regenerates it
# from pyproject.toml: the runtime dependencies and the postgres extra, for Python 3.11 on
# Linux), so that a code change does not reinstall them and every build gets the same ones.
# Every dependency ships manylinux wheels: no compiler is needed.
COPY requirements.lock ./
RUN pip install --require-hashes --only-binary=:all: -r requirements.lock

# The package itself (installs the `hailfleet` command); the source is removed afterwards so
# that nothing in /app shadows the installed package.
COPY pyproject.toml README.md ./
COPY app/ app/
COPY sim_client/ sim_client/
COPY migrations/ migrations/
RUN pip install --no-deps . && rm -rf build ./*.egg-info app sim_client migrations requirements.lock \
 && python -c "import app.migrate as m; assert (m.MIGRATIONS / 'env.py').is_file(), m.MIGRATIONS"

RUN useradd --system --uid 10001 --home-dir /app --shell /usr/sbin/nologin hailfleet \
 && mkdir -p /data \
 && chown hailfleet:hailfleet /data
VOLUME ["/data"]
ENV HAILFLEET_DATABASE_URL=sqlite:////data/hailfleet.db
USER hailfleet

EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
  CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4)"]
ENTRYPOINT ["hailfleet", "serve", "--host", "0.0.0.0", "--port", "8000"]
