"""The running system: co-simulation, the device protocol over Zenoh, safety, the CLI."""
