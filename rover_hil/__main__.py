"""``python -m rover_hil`` = the ``rover-hil`` command."""

from rover_hil.cli import main

if __name__ == "__main__":
    main(prog_name="rover-hil")
