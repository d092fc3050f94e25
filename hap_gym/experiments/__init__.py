"""The paper's experiments: resumable benchmark sweeps on local workers or a Ray cluster
(`sweep`, `executors`, `trial`) and the report of its figures and tables (`report`); their
commands are `hap_gym.cli.experiments`'s."""
