<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="integrator" instantiationToken="{5f7a2a34-5d0e-4c36-9d5e-0b9a1c3e7a01}"
  description="x' = u; fails on request" generationTool="skidsteer-cosim tests">
  <CoSimulation modelIdentifier="integrator" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="true" canSerializeFMUState="true"/>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.01"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="u" valueReference="1" causality="input" variability="continuous" start="0" description="rate"/>
    <Float64 name="x" valueReference="2" causality="output" variability="continuous" initial="exact" start="0" description="integral of u"/>
    <Float64 name="fail_time" valueReference="3" causality="parameter" variability="fixed" start="1e9"/>
    <Int32 name="fail_mode" valueReference="4" causality="parameter" variability="fixed" start="0" min="0" max="5" description="0 none, 1 discard, 2 error, 3 warning, 4 fatal, 5 terminate"/>
    <Float64 name="max_step" valueReference="5" causality="parameter" variability="fixed" start="1e9"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="2" dependencies=""/>
  </ModelStructure>
</fmiModelDescription>
