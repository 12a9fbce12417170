"""fgc_testing: the test double of the bus (FakeBus over an in-memory FakeBroker), for tests and benchmarks only.

It sits beside the runtime (it builds on fgc_common.bus_base), never under a service: no module of
services/ imports it (tests/test_habits.py), and the deploy copies leave it out.
"""
