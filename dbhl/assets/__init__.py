"""Files shipped with dbhl: the trained policy of docs/results.md (policies/dbhl, from the
training lineage in lineage/ that its RESULTS.json names) and the former one (policies/dbhl-cpu,
with its checkpoint)."""
