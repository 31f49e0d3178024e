from pcstrain.cli import main

main()
