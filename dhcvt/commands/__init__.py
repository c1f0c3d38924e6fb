"""Subcommands of ``dhcvt``, discovered automatically.

Each module here defines

* ``COMMAND``: the words that select it, e.g. ``("fit", "hysteresis")``;
* ``HELP``: a one-line description;
* ``register(parser)``: add its arguments to an ``argparse.ArgumentParser``;
* ``run(args) -> int``: do the work (parse → read → one library call → write), return the exit
  code. Expected failures raise the libraries' ``ValueError``/``RuntimeError``/``OSError``
  subclasses; the shell turns them into a one-line message.
"""
