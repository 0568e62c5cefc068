"""The seed's simulations as functions the CLI calls (simulation 1: :mod:`.encounter`)."""
