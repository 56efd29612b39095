"""app: the qh-sandbox viser front end and command line."""
