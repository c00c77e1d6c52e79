"""The DBHL task: a batched torch environment on a simulator backend."""
