"""The subcommands of ``armsim`` (``armsim.experiments.cli``), one module each."""
