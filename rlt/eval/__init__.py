"""Policy evaluation: seeded episodes -> per-episode rows -> aggregates (success, throughput)."""
