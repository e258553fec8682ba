from plant_emulator.cli import main

raise SystemExit(main())
