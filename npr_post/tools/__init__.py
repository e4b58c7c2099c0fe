"""Tools built on the layers below: input loading for the commands, stylize, inspect,
check-edges and tune."""
