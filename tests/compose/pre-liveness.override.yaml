# Used by tests/compose/stack_check.py only while services/fgc_common/health.py (the liveness contract:
# heartbeat file + `python -m fgc_common.health`) is missing from the checkout: the Python services'
# HEALTHCHECKs cannot pass without it, so the services that wait for the recorder wait for it to start
# instead of to be healthy. Once the liveness code is there this file is not used; delete it then.
services:
  scheduler:
    depends_on:
      recorder: { condition: service_started }
  dashboard:
    depends_on:
      recorder: { condition: service_started }
