"""Whole-stack tools: the ``matter-transport`` command and ``bringup``. They reach the upper
packages only through tables of module names (commands, nodes), imported when used."""
