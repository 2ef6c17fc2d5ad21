"""The harness: CLI, dataset readers, GT preparation, runner, caching, training loop."""
