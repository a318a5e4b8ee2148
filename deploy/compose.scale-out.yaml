# Three monitors as one monitor group, over compose.yaml:
#
#   docker compose -f compose.yaml -f deploy/compose.scale-out.yaml up
#
# Every member watches every gearbox's data ('*') and the group shares them out by itself
# (rendezvous hashing over the members' liveliness tokens): each gearbox is monitored by exactly one
# member, a member that stops or dies has its gearboxes taken over by the others with their state,
# and a member added later (`docker compose ... up --scale` of a copy of monitor-c) takes only its
# share (tests/test_compose.py checks the profile; docs/streaming.md, "A monitor group"). The
# members share one state volume: a member that comes to own a gearbox with no replica of its
# state (its owner and standby gone at once) resumes it from the last saved state there.
# Paths are relative to compose.yaml's folder.

x-ca: &ca {type: bind, source: ./deploy/certs/ca.pem, target: /certs/ca.pem, read_only: true, bind: {create_host_path: false}}
x-client: &client {type: bind, source: ./deploy/client.json5, target: /deploy/client.json5, read_only: true, bind: {create_host_path: false}}
x-member: &member
  image: gearmon:latest
  restart: unless-stopped
  depends_on: [router]
  networks: [gearmon]
  command: ["monitor", "--gearbox", "*", "--group", "plant", "--state-dir", "/data/state",
            "--zenoh-config", "/deploy/client.json5"]
  volumes:
    - monitor-state:/data/state
    - *client
    - *ca
    - {type: bind, source: ./deploy/certs/monitor.pem, target: /certs/node.pem, read_only: true, bind: {create_host_path: false}}
    - {type: bind, source: ./deploy/certs/monitor.key, target: /certs/node.key, read_only: true, bind: {create_host_path: false}}

services:
  monitor:
    command: ["monitor", "--gearbox", "*", "--group", "plant", "--state-dir", "/data/state",
              "--zenoh-config", "/deploy/client.json5"]

  monitor-b: *member

  monitor-c: *member
