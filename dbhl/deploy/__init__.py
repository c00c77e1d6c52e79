"""Deployment on the H1-2 over DDS (docs/deploy.md).

messages   LowCmd / LowState as C structs, their CRC, the wireless remote (no DDS needed)
cdr        the same messages in DDS's wire encoding (plain CDR), fast
idl        the Cyclone DDS IDL types the robot uses (needs the deploy extra)
dds        one participant on a domain and interface: publish one topic, take another
controller one control cycle: safety sequence, watchdog, clamps, the policy
loop       `dbhl deploy`: the controller on absolute deadlines, dry run, cycle log
cycle_log  the per-cycle log and its plot
simrobot   the simulated robot: MuJoCo, the motors' PD law from LowCmd, LowState
robot_server  `dbhl sim-robot`: the simulated robot in real time on DDS
remote_script the simulated robot's scripted remote and gantry
"""
