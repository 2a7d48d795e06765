"""``python -m pendular``: the ``pendular`` command line."""

from pendular.train.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
