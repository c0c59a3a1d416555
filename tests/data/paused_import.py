"""Import a file into a trial store and stop inside the transaction after its first chunk.

    python paused_import.py STORE FILE MARKER

Once the first chunk of rows is loaded (not committed), it writes its pid to MARKER and sleeps, to be
killed there (the kill -9 tests of the store).
"""

import os
import sys
import time

from vaplan.data import import_file, open_store


def main() -> int:
    store, path, marker = sys.argv[1:4]

    def pause(loaded: int, total: int) -> None:
        with open(marker, "w") as fh:
            fh.write(str(os.getpid()))
        time.sleep(120)

    with open_store(store) as st:
        import_file(st, path, on_chunk=pause)
    return 1  # never reached: the test kills it in pause


if __name__ == "__main__":
    raise SystemExit(main())
