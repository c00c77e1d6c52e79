"""Deployment on the real H1-2 over DDS. So far: the low-level messages, their CRC and the
remote (`messages`), and the controller's per-cycle logic — safety sequence, watchdog, clamps —
independent of the transport (`controller`). The DDS transport, `dbhl deploy`, `dbhl sim-robot`
and the end-to-end test are not built yet."""
