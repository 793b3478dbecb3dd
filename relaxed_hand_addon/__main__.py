"""``python -m relaxed_hand_addon ...`` (with the pip bpy module): see cli.py."""

import sys

from .cli import main

sys.exit(main())
