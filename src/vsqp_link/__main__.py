"""``python -m vsqp_link``: the same as the ``vsqp-link`` command."""

from vsqp_link._entry import entry

entry()
