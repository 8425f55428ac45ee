from formation_bridge.cli import main

raise SystemExit(main())
