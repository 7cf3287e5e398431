# One image for every service of docker-compose.yml (see that file; `python -m testbed.run.compose` writes it).
#   target "testbed": the fdm_servers and the realtime agents (scripted pilot; no torch needed)
#   target "viewer":  the same plus Debian's FlightGear, for the optional multiplayer viewer
FROM python:3.11-slim AS testbed
WORKDIR /app
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
# The runtime dependencies of fdm_server and testbed.run.agent_proc only: `pip install .` would pull the
# torch pin (training), which the realtime services do not import.
RUN pip install "jsbsim>=1.2,<2" "numpy>=1.24" "click>=8.1" "rich>=13" "defusedxml>=0.7" "pymap3d>=3.0"
COPY pyproject.toml README.md ./
COPY protocol ./protocol
COPY fdm_server ./fdm_server
COPY agents ./agents
COPY testbed ./testbed
RUN pip install --no-deps . && useradd --create-home --uid 1000 swarm
USER swarm
CMD ["testbed", "up", "--help"]

FROM testbed AS viewer
USER root
RUN apt-get update && apt-get install -y --no-install-recommends flightgear \
    && rm -rf /var/lib/apt/lists/*
ENV PATH="/usr/games:${PATH}"
USER swarm
