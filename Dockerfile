# The SAMIL service (API + worker) with the bundled model.
#   docker build -t samil . && docker run -p 8000:8000 -e SAMIL_API_KEY=change-me samil
# Binding 0.0.0.0 means API keys are required on write endpoints (SAMIL_API_KEY seeds one).
FROM python:3.10-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 \
    HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 \
    MUJOCO_GL=egl \
    SAMIL_HOST=0.0.0.0 SAMIL_PORT=8000 SAMIL_DATA_DIR=/data

# mujoco (safety-gymnasium) needs OpenGL libraries even headless
RUN apt-get update && apt-get install -y --no-install-recommends \
        libgl1 libglfw3 libegl1 libosmesa6 git \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
# Everything from PyPI as pinned in pyproject.toml (torch from PyPI is a CUDA build; it runs
# on the CPU as is)
COPY pyproject.toml README.md ./
COPY samil_core ./samil_core
COPY app ./app
COPY clients ./clients
RUN pip install .
COPY models ./models
COPY scripts/serve.sh ./scripts/serve.sh

ENV SAMIL_MODEL_DIR=/app/models/samil
RUN useradd --create-home samil && mkdir -p /data && chown samil /data
USER samil
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=3s --start-period=60s \
    CMD python -c "import urllib.request,sys; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/readyz').status != 200)"
CMD ["python", "-m", "app.serve"]
