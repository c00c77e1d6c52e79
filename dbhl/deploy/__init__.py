"""Deployment on the real H1-2 over DDS. So far: the low-level messages, their CRC and the
remote (`dbhl.deploy.messages`); the controller and the simulated robot are not built yet."""
