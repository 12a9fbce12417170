"""The rig harness: real parts started, watched and stopped for tests, benchmarks and make targets.

Not a service and never imported by one (services/ sits below it; tests/ and benchmarks/ above). The
pytest fixtures that wrap it are tests/conftest.py's. Its public interface, one module a concern:

    tests.harness.rigconfig     SIM_CONFIG, load_sim(), deep_merge(), dump_toml(): rig config files
    tests.harness.broker        Broker (a real Mosquitto with the rig's access control), free_port(), credentials_dir()
    tests.harness.bus_probe     Probe (records every message, checks the contract), RawClient
    tests.harness.fake_cameras  start_fake_cameras(), camera_address(), test_net(), skip_reason()
    tests.harness.stack         Stack (services as subprocesses, one log each), COMMANDS
    tests.harness.procs         stop_process(), kill_process()
    tests.harness.wait          wait_until(), wait_stable(): the one way to wait
    tests.harness.fakes         FakeBus helpers for shell tests: service_config(), Clock, client()
    tests.harness.contract_check  problems(): the contract check of one message
    tests.harness.workers       this process's share of the machine under pytest-xdist (net, ports)
"""
