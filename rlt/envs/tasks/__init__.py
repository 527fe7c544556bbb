"""The four precision tasks: ethernet, charger, screw, zip_tie (see rlt/envs/registry.py)."""
