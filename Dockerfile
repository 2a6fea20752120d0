# A workstation image that runs on any x86-64 host with AVX2 or better: llama.cpp is built with every CPU
# variant as its own library (GGML_BACKEND_DL, GGML_CPU_ALL_VARIANTS) and picks the best one at run time;
# the AMX variant is removed (VMs advertise AMX and forbid it). Models come from models/manifest.toml
# (their PyPI carrier packages, checksums verified).
#   docker build -t m2hri-edge .
#   docker run --rm -it m2hri-edge m2hri run --config configs/workstation.toml
#   docker run --rm m2hri-edge m2hri doctor        # which variant this host got
# The all-variants build compiles llama.cpp's CPU backend 14 times, several times longer than the
# single-CPU build (6-8 minutes on 2 idle cores); the image itself has not been built on the project's
# machines, which have no Docker daemon (scripts/llama_build.sh; docs/BENCHMARKS.md, Portability).
# For a faster build that runs only on CPUs
# like the build host, pass --build-arg LLAMA_BUILD=native and tag it by the host's instruction sets
# (`python3 -m m2hri_edge.cpu_features key`), e.g. m2hri-edge:x86_64-...-avx512.
FROM python:3.11-slim-bookworm

ARG LLAMA_BUILD=portable
RUN apt-get update \
 && apt-get install -y --no-install-recommends build-essential cmake git espeak-ng libportaudio2 \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/m2hri-edge
COPY pyproject.toml README.md ./
COPY m2hri_edge ./m2hri_edge
COPY m2hri_wire ./m2hri_wire
COPY twin ./twin
COPY nao_client ./nao_client
COPY configs ./configs
COPY scenarios ./scenarios
COPY models/manifest.toml models/README.md ./models/
COPY scripts ./scripts

# setup.sh pins the CPU torch and builds llama-cpp-python (scripts/llama_build.sh); the wheel cache
# lives in the build stage only
ENV VENV=/opt/venv PATH=/opt/venv/bin:$PATH HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 M2HRI_CACHE=/tmp/m2hri-cache
RUN if [ "$LLAMA_BUILD" = portable ]; then export M2HRI_LLAMA_BUILD=portable; fi \
 && scripts/setup.sh \
 && m2hri models install --config configs/workstation.toml --drop-wheels --no-progress \
 && m2hri models verify --no-progress \
 && rm -rf /tmp/m2hri-cache

CMD ["m2hri", "run", "--config", "configs/workstation.toml"]
