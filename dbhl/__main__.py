"""`python -m dbhl ...` = the `dbhl` command (also what torchrun launches)."""

import sys

from dbhl.cli.main import main

sys.exit(main())
