from pcstrain.cli import main

if __name__ == "__main__":  # not in the processes dask spawns, which import this module as __mp_main__
    main()
