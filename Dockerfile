# The quality service image: `fidelity serve` under uvicorn (stateless: scale out behind a balancer).
FROM python:3.11-slim
WORKDIR /app
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1
COPY pyproject.toml README.md ./
COPY fidelity ./fidelity
COPY device_profiles ./device_profiles
COPY simulator ./simulator
COPY renderer ./renderer
COPY service ./service
RUN pip install --no-cache-dir .
EXPOSE 8000
USER nobody
CMD ["fidelity", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "4"]
