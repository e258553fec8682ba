from bench.cli import entry

if (
    __name__ == "__main__"
):  # a spawned worker process (bench run --jobs) imports this module again: it must not run
    entry()
