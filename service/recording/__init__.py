"""MCAP recording, reading and replay of the service (docs/recording.md)."""
