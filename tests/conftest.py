import os

# Tests must not depend on the machine's core count or render windows.
os.environ.setdefault("MPLBACKEND", "Agg")
