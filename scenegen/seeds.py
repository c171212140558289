"""Moved to :mod:`scenegen.app.seeds`; this path forwards there for one release."""

from scenegen._moved import forward

forward(__name__)
