"""The ``ocon`` console script: one entry point, one sub-command module per package."""
