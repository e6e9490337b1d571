# The aerofdc pipeline. Each stage runs its pipelines/ script on params.yaml (the composition
# of conf/, see README) and declares its script, its src modules and only its own params.
stages:
  simulate:
    cmd: python pipelines/simulate.py --params params.yaml
    deps:
      - pipelines/simulate.py
      - src/aerofdc/simulate.py
      - src/aerofdc/pilots.py
      - src/aerofdc/jsbsim_models.py
      - src/aerofdc/signals.py
      - src/aerofdc/figures.py
      - src/aerofdc/io.py
      - src/aerofdc/config.py
      - src/aerofdc/stage.py
    params:
      - aircraft
      - flights
      - simulate
    outs:
      - data/flights
      - reports/flights:
          cache: false

  inject:
    cmd: python pipelines/inject.py --params params.yaml
    deps:
      - pipelines/inject.py
      - src/aerofdc/faults.py
      - src/aerofdc/simulate.py  # flight_seed
      - src/aerofdc/signals.py
      - src/aerofdc/figures.py
      - src/aerofdc/io.py
      - src/aerofdc/config.py
      - src/aerofdc/stage.py
      - data/flights
    params:
      - inject
    outs:
      - data/injected
      - reports/injection.png:
          cache: false

  stack:
    cmd: python pipelines/stack.py --params params.yaml
    deps:
      - pipelines/stack.py
      - src/aerofdc/sdi.py
      - src/aerofdc/faults.py  # class names
      - src/aerofdc/signals.py
      - src/aerofdc/figures.py
      - src/aerofdc/io.py
      - src/aerofdc/config.py
      - src/aerofdc/stage.py
      - data/injected
    params:
      - sdi
    outs:
      - data/sdi
      - reports/sdi_examples.png:
          cache: false
      - reports/sdi_classes.csv:
          cache: false

  augment:
    foreach: ${augment.methods}
    do:
      cmd: python pipelines/augment.py --params params.yaml 'augment.methods=[${item}]'
      deps:
        - pipelines/augment.py
        - src/aerofdc/augment.py
        - src/aerofdc/faults.py  # class names, fault sensors
        - src/aerofdc/signals.py
        - src/aerofdc/figures.py
        - src/aerofdc/io.py
        - src/aerofdc/config.py
        - src/aerofdc/stage.py
        - data/sdi
      params:
        - augment.image_size
      outs:
        - data/augment/${item}.npy
        - reports/augment/${item}.png:
            cache: false
        - reports/augment/${item}.json:
            cache: false
