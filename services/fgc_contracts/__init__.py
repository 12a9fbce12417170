"""fgc_contracts: the contract tooling, above every service — `make generate` (codegen) renders the derived
files from the registry, the services' config models and transition tables; the AsyncAPI document; the
camera-service's config model, which only the tooling and the tests read in Python (the C++ validates
against the schema rendered from it).

Nothing of it runs on a rig: no service imports it (tests/test_habits.py), and the deploy copies leave it out.
"""
