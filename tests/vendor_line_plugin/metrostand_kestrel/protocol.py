"""The Kestrel line protocol (ASCII, one request line, one reply line, ``\\n``); angles deg, rates deg/s, 6 decimals.

Axes are letters O (outer), M (middle), I (inner).

=================  ==============================================================
request            reply
=================  ==============================================================
``ID?``            ``ID <vendor>,<model>,<serial>,<firmware>``
``MOV <ax> <deg>`` ``OK`` or ``ERR <code> <text>``
``RAT <ax> <v>``   ``OK`` or ``ERR <code> <text>``
``HLT <ax>``       ``OK``
``POS? <ax>``      ``POS <ax> <deg> <flags>``: any of M (moving), R (at rest), L (interlock open), or ``-``
``RAT? <ax>``      ``RAT <ax> <deg/s>``
=================  ==============================================================
"""
from __future__ import annotations

import re

LETTER = {"outer": "O", "middle": "M", "inner": "I"}
AXIS = {v: k for k, v in LETTER.items()}
NUM = r"[-+]?[0-9]+\.[0-9]+"
POS_RE = re.compile(rf"^POS ([OMI]) ({NUM}) ([MRL]+|-)$")
RAT_RE = re.compile(rf"^RAT ([OMI]) ({NUM})$")
ID_RE = re.compile(r"^ID ([^,]+),([^,]+),([^,]*),([^,]*)$")
ERR_RE = re.compile(r"^ERR ([0-9]{1,3}) (.*)$")
