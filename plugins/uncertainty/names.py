"""Names the budget and certificate commands share: the budget document's format, the option that budgets
a result its own checks reject and the one that certifies a result not traceable to the SI. Here, so that the
certificate module (loaded on use) need not import the commands module that loads it.
"""
from metrostand.validation import schema_format

FORMAT = schema_format("metrostand-budget-1.schema.json")  # metrostand-budget/1, stated in its schema only
ACCEPT_SUSPECT = "--accept-suspect"  # budget and certificate: use a result its own checks reject, saying so
ACCEPT_UNTRACEABLE = "--accept-untraceable"  # certificate: issue one of a simulated stand or of assumed inputs, saying so
