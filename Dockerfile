# One image for every service of docker-compose.yml (see that file; `python -m testbed.run.compose` writes it).
#   target "testbed": the fdm_servers and the realtime agents, flying the shipped policies (torch, CPU build)
#   target "viewer":  the same plus Debian's FlightGear, for the optional multiplayer viewer
#   target "trainer": the same plus Ray, for training the trackers on a Ray cluster (profile train)
# Debian 12 (bookworm): its flightgear package is the 2020.3 that the conformance suite checks.
FROM python:3.11-slim-bookworm AS testbed
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
# torch first, from PyTorch's CPU index (PyPI's Linux wheel is the CUDA build: gigabytes the agents never
# use). 2.13.0 lies in pyproject.toml's torch range, so installing the project below keeps it.
RUN pip install "torch==2.13.0" --index-url https://download.pytorch.org/whl/cpu
WORKDIR /src
COPY pyproject.toml setup.py README.md ./
COPY protocol ./protocol
COPY fdm_server ./fdm_server
COPY agents ./agents
COPY testbed ./testbed
COPY bench ./bench
# setup.py compiles the C codec, so a compiler is there for the install only. The sources go afterwards:
# a copy in the working directory would shadow the installed packages (and their compiled modules).
# /opt/policies points at the installed shipped policies, for docker-compose.yml's --policy paths.
RUN apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev \
    && pip install . \
    && apt-get purge -y --auto-remove gcc libc6-dev && rm -rf /var/lib/apt/lists/* \
    && cd / && rm -rf /src \
    && python -c "import protocol.generic._rawcodec, torch, jsbsim" \
    && ln -s "$(python -c 'import agents.policies as p; print(p.POLICY_DIR)')" /opt/policies \
    && test -f /opt/policies/target_a2c.pt \
    && useradd --create-home --uid 1000 swarm
WORKDIR /home/swarm
USER swarm
CMD ["testbed", "up", "--help"]

FROM testbed AS viewer
USER root
RUN apt-get update && apt-get install -y --no-install-recommends flightgear \
    && rm -rf /var/lib/apt/lists/*
ENV PATH="/usr/games:${PATH}"
USER swarm

# target "trainer": the same plus the ray extra, for the A3C trackers on a Ray cluster
# (docker compose --profile train: a Ray head and scalable Ray worker nodes).
FROM testbed AS trainer
USER root
RUN pip install "ray==2.60.0"
USER swarm
