# The quality service image: `fidelity serve` under uvicorn (stateless: scale out behind a balancer).
# The base image is pinned to an exact release tag (the development machines reach no registry to
# read its digest); to pin the digest as well: `docker buildx imagetools inspect IMAGE:TAG` and
# write `FROM IMAGE:TAG@sha256:...`. Python packages come from requirements-runtime.lock, with hashes.
FROM python:3.11.13-slim-bookworm
WORKDIR /app
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_DISABLE_PIP_VERSION_CHECK=1
# the dependencies first: their layer is rebuilt only when the lock changes
COPY requirements-runtime.lock ./
RUN pip install --no-cache-dir --require-hashes -r requirements-runtime.lock
COPY pyproject.toml README.md ./
COPY fidelity ./fidelity
COPY contracts ./contracts
COPY device_profiles ./device_profiles
COPY governors ./governors
COPY simulator ./simulator
COPY renderer ./renderer
COPY service ./service
COPY client ./client
RUN pip install --no-cache-dir --no-deps --no-build-isolation . && rm -rf build
EXPOSE 8000
USER nobody
# liveness: the process answers; readiness (the database too) is /readyz, which compose checks
HEALTHCHECK --interval=10s --timeout=3s --start-period=20s --retries=3 \
  CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=2)"]
CMD ["fidelity", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "4"]
