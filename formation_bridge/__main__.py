from formation_bridge.commands.cli import main

raise SystemExit(main())
