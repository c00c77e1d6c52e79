"""Files shipped with dbhl: the trained policy of docs/results.md (policies/dbhl-cpu)."""
