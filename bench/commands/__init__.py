"""Sub-commands of the `reconbench` CLI."""
