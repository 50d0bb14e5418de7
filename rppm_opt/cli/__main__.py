"""``python -m rppm_opt.cli``: the ``rppm-opt`` command line."""

from rppm_opt.cli import app

app()
