"""The status dashboard: a FastAPI reader of the bus and the recorder's store, steering only through control/set."""
