# Relaxed Hand: bake the hands of many shots on a render farm.
#
# An Open Job Description job template (https://github.com/OpenJobDescription): AWS Deadline
# Cloud runs it as it is, and `openjd run` (pip install openjd-cli) runs it on one machine:
#
#   openjd check farm/relaxed_hand_bake.yaml
#   openjd run farm/relaxed_hand_bake.yaml -p 'ShotFiles=["/shots/sh010.blend","/shots/sh020.blend"]' \
#       -p OutputDir=/shots/relaxed -p Mode=dynamic
#
# Step BakeShot has one task per shot, so the farm spreads the shots over its workers; each task
# runs `bake-many` on its one shot (the output OutputDir/<shot name>, written atomically; a shot
# whose output is up to date is skipped). Step Summary runs after every shot baked and writes
# OutputDir/relaxed_hand_summary.json (per shot: status, output, keys, timings, the bake report).
# Workers run a POSIX shell (Linux, macOS).
specificationVersion: jobtemplate-2023-09
extensions: [EXPR]
name: "Relaxed Hand bake ({{Param.Mode}})"
description: Bakes relaxed hands (wrist and fingers under gravity) into copies of the shots.
parameterDefinitions:
  - name: ShotFiles
    type: LIST[PATH]
    objectType: FILE
    dataFlow: IN
    description: The shots to bake (.blend files); one task per shot.
    userInterface:
      label: Shot files
  - name: OutputDir
    type: PATH
    objectType: DIRECTORY
    dataFlow: OUT
    description: Where the baked copies are written, under the shots' own file names.
    userInterface:
      label: Output folder
  - name: Mode
    type: STRING
    allowedValues: [kinematic, dynamic]
    default: kinematic
    description: kinematic (the lookup, instant) or dynamic (simulated, with inertia).
  - name: Hands
    type: STRING
    allowedValues: ["left,right", left, right]
    default: "left,right"
  - name: Preroll
    type: STRING
    default: ""
    maxLength: 32
    description: "Dynamic only: simulate holding the first pose this long first: frames (24f) or seconds (1.0s); empty for none."
  - name: Passive
    type: STRING
    allowedValues: [as set per hand, physiological, paper]
    default: as set per hand
    description: The passive joint model; a stored model of the other one is rebuilt.
  - name: RelaxedHandCommand
    type: STRING
    default: blender -b -c relaxed_hand
    minLength: 1
    description: >-
      How a worker runs Relaxed Hand: Blender with the extension installed (the default), or
      "python -m relaxed_hand_addon" where the pip bpy module is installed. Shell words; quote a
      path that holds spaces.
steps:
  - name: BakeShot
    parameterSpace:
      taskParameterDefinitions:
        - name: Shot
          type: PATH
          range: "{{RawParam.ShotFiles}}"
    script:
      actions:
        onRun:
          command: bash
          args:
            - "-c"
            - &run |
              set -eu
              eval "relaxed_hand=($1)"
              out=$2 mode=$3 hands=$4 preroll=$5 passive=$6 report=$7
              shift 7
              extra=()
              if [ -n "$preroll" ]; then extra+=(--preroll "$preroll"); fi
              if [ "$passive" != "as set per hand" ]; then extra+=(--passive "$passive"); fi
              if [ -n "$report" ]; then extra+=(--report "$report"); fi
              exec "${relaxed_hand[@]}" bake-many "$@" --out-dir "$out" --jobs 1 --mode "$mode" --hands "$hands" ${extra[@]+"${extra[@]}"}
            - relaxed_hand
            - "{{Param.RelaxedHandCommand}}"
            - "{{Param.OutputDir}}"
            - "{{Param.Mode}}"
            - "{{Param.Hands}}"
            - "{{Param.Preroll}}"
            - "{{Param.Passive}}"
            - ""
            - "{{Task.Param.Shot}}"
  - name: Summary
    dependencies:
      - dependsOn: BakeShot
    script:
      actions:
        onRun:
          command: bash
          args:
            - "-c"
            - *run
            - relaxed_hand
            - "{{Param.RelaxedHandCommand}}"
            - "{{Param.OutputDir}}"
            - "{{Param.Mode}}"
            - "{{Param.Hands}}"
            - "{{Param.Preroll}}"
            - "{{Param.Passive}}"
            - "{{Param.OutputDir}}/relaxed_hand_summary.json"
            - "{{Param.ShotFiles}}"
