"""Run compose.yaml's services as local processes around a Python zenoh router (no Docker needed)."""
