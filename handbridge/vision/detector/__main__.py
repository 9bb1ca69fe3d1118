"""``python -m handbridge.vision.detector install|status``: the detector's model files
(set-up time only; see `handbridge.vision.detector.models`)."""

from handbridge.vision.detector.models import main

raise SystemExit(main())
