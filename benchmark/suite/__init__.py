"""The paper's experiment suite in simulation: experiments as data (``benchmark/experiments.toml``),
a resumable runner (local processes or Ray) and the report."""
