"""Built-in scenario files (TOML), loaded by name with ``swarmguard.load_scenario``."""
