"""dexroll: dexterous manipulation through rolling.

A two-finger hand with three motors reorients an object by rolling it between flat
fingers (Bicchi & Sorrentino). dexroll plans those motions, senses the contacts with an
intrinsic tactile sensor, estimates the object's shape and pose, and executes plans on
the real hand or a simulator. See ``docs/architecture.md``.
"""

__version__ = "0.1.0"
