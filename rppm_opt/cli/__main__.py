"""``python -m rppm_opt.cli``: the ``rppm-opt`` command line."""

from rppm_opt.cli import app

if __name__ == "__main__":  # importing this module (a docs build does) runs nothing
    app()
