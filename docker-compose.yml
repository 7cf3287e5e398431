# Generated from testbed/scenarios/default.toml by `python -m testbed.run.compose` -- do not edit by hand;
# tests/testbed/test_compose.py checks it against the Compose specification and the scenario.
#   docker compose up --build                    # servers + agents of the built-in scenario
#   docker compose --profile viewer up --build   # ... and a FlightGear window (host X display)
#   docker compose --profile train up --build --scale ray-worker=4 ray-head ray-worker   # a Ray cluster;
#   docker compose exec ray-head testbed train trackers --backend ray --ray-address auto --workers 4
services:
  fdm-tgt:
    image: swarm-testbed:latest
    build: {context: ., target: testbed}
    command: [python, -m, fdm_server, --aircraft, c172p, --lat-deg, '37.6189000', --lon-deg, '-122.3750000', --alt-ft,
      '3000.0', --heading-deg, '280.00', --speed-kt, '95.0', --trim, --listen, '0.0.0.0:5500', --mgmt, '0.0.0.0:5501',
      --mode, realtime, --physics-hz, '120', --frames-per-step, '12', --state-hz, '30', --callsign, TGT, --on-silence,
      hold, --seed, '1', --state-to, 'agent-tgt:5502', --state-to, 'agent-trk1:5513', --state-to, 'agent-trk2:5523',
      --mp-to, 'viewer:5000', --allow, 10.55.0.0/24, --mgmt-allow, 10.55.0.0/24]
    restart: on-failure
    networks: [swarm]
    ports: ['127.0.0.1:5500:5500/udp', '127.0.0.1:5501:5501/udp']
  agent-tgt:
    image: swarm-testbed:latest
    build: {context: ., target: testbed}
    command: [python, -m, testbed.run.agent_proc, --role, target, --callsign, TGT, --ctrl, 'fdm-tgt:5500', --mgmt,
      'fdm-tgt:5501', --state-listen, '0.0.0.0:5502', --policy, /opt/policies/target_a2c.pt, --agent-hz, '10',
      --course-seed, '1', --course-duration-s, '600', --start, '280,3000,95']
    restart: on-failure
    networks: [swarm]
    depends_on: [fdm-tgt]
  fdm-trk1:
    image: swarm-testbed:latest
    build: {context: ., target: testbed}
    command: [python, -m, fdm_server, --aircraft, c172p, --lat-deg, '37.6194580', --lon-deg, '-122.3724550', --alt-ft,
      '3000.0', --heading-deg, '280.00', --speed-kt, '95.0', --trim, --listen, '0.0.0.0:5510', --mgmt, '0.0.0.0:5511',
      --mode, realtime, --physics-hz, '120', --frames-per-step, '12', --state-hz, '30', --callsign, TRK1, --on-silence,
      hold, --seed, '1', --state-to, 'agent-trk1:5512', --mp-to, 'viewer:5000', --allow, 10.55.0.0/24, --mgmt-allow,
      10.55.0.0/24]
    restart: on-failure
    networks: [swarm]
    ports: ['127.0.0.1:5510:5510/udp', '127.0.0.1:5511:5511/udp']
  agent-trk1:
    image: swarm-testbed:latest
    build: {context: ., target: testbed}
    command: [python, -m, testbed.run.agent_proc, --role, tracker, --callsign, TRK1, --ctrl, 'fdm-trk1:5510',
      --mgmt, 'fdm-trk1:5511', --state-listen, '0.0.0.0:5512', --policy, /opt/policies/tracker_a3c.pt, --agent-hz,
      '10', --target-listen, '0.0.0.0:5513', --slot, '60,40,0']
    restart: on-failure
    networks: [swarm]
    depends_on: [fdm-trk1]
  fdm-trk2:
    image: swarm-testbed:latest
    build: {context: ., target: testbed}
    command: [python, -m, fdm_server, --aircraft, c172p, --lat-deg, '37.6176860', --lon-deg, '-122.3728490', --alt-ft,
      '3000.0', --heading-deg, '280.00', --speed-kt, '95.0', --trim, --listen, '0.0.0.0:5520', --mgmt, '0.0.0.0:5521',
      --mode, realtime, --physics-hz, '120', --frames-per-step, '12', --state-hz, '30', --callsign, TRK2, --on-silence,
      hold, --seed, '1', --state-to, 'agent-trk2:5522', --mp-to, 'viewer:5000', --allow, 10.55.0.0/24, --mgmt-allow,
      10.55.0.0/24]
    restart: on-failure
    networks: [swarm]
    ports: ['127.0.0.1:5520:5520/udp', '127.0.0.1:5521:5521/udp']
  agent-trk2:
    image: swarm-testbed:latest
    build: {context: ., target: testbed}
    command: [python, -m, testbed.run.agent_proc, --role, tracker, --callsign, TRK2, --ctrl, 'fdm-trk2:5520',
      --mgmt, 'fdm-trk2:5521', --state-listen, '0.0.0.0:5522', --policy, /opt/policies/tracker_a3c.pt, --agent-hz,
      '10', --target-listen, '0.0.0.0:5523', --slot, '60,-40,0']
    restart: on-failure
    networks: [swarm]
    depends_on: [fdm-trk2]
  viewer:
    image: swarm-testbed:viewer
    build: {context: ., target: viewer}
    profiles: [viewer]
    command: [/usr/games/fgfs, --fdm=null, --aircraft=ufo, --callsign=viewer, '--multiplay=out,10,0.0.0.0,5001',
      '--multiplay=in,10,0.0.0.0,5000', --disable-ai-traffic, --disable-real-weather-fetch, --timeofday=noon,
      --airport=KSFO]
    environment: {DISPLAY: '${DISPLAY:-:0}'}
    volumes: ['/tmp/.X11-unix:/tmp/.X11-unix']
    networks: [swarm]
  ray-head:
    image: swarm-testbed:trainer
    build: {context: ., target: trainer}
    profiles: [train]
    networks: [swarm]
    shm_size: 1gb
    restart: on-failure
    command: [ray, start, --head, --port=6379, --num-cpus=0, --block]
    volumes: ['./runs:/home/swarm/runs']
  ray-worker:
    image: swarm-testbed:trainer
    build: {context: ., target: trainer}
    profiles: [train]
    networks: [swarm]
    shm_size: 1gb
    restart: on-failure
    command: [ray, start, '--address=ray-head:6379', --num-cpus=1, --block]
    depends_on: [ray-head]
networks:
  swarm:
    ipam:
      config:
      - {subnet: 10.55.0.0/24}
