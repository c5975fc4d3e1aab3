"""Deployment: systemd units from the topology, the Zenoh router, sd_notify, the Rerun monitor."""
