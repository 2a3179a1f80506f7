"""The project's shared errors, raised in every layer and caught by the ``cuas`` command.

A ``UserError`` is the user's input being wrong (a flag, a YAML key, a missing file): the command
prints its message as one line and exits 2, without a traceback. A ``LinkError`` is the other
end of a link not answering; ``TrialChanged`` is the link carrying another trial than the one in
play.
"""

from __future__ import annotations


class UserError(Exception):
    """An error caused by the user's input: printed as one line, exit code 2, no traceback."""


class ConfigError(UserError, ValueError):
    """A configuration value is wrong; the message names the file and the key."""


class LinkError(RuntimeError):
    """The other end stopped answering (after the bounded retries)."""


class TrialChanged(LinkError):
    """The link carries another trial than the one being played: the swarm was restarted (another
    swarm now answers at the clock), or someone else reset it. The trial in play cannot go on;
    ``MavlinkLink.adopt`` takes over the new one (real time), ``reset`` starts a fresh one."""
