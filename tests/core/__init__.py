"""Tests of the controller as a whole: session, config, cli, personality and the cross-package contracts."""
