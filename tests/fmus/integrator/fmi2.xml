<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="integrator" guid="{5f7a2a34-5d0e-4c36-9d5e-0b9a1c3e7a01}"
  description="x' = u; fails on request" generationTool="skidsteer-cosim tests" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="integrator" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true" canSerializeFMUstate="true"/>
  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logEvents"/>
    <Category name="logStatusWarning"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.01"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="1" causality="input" variability="continuous" description="rate"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="x" valueReference="2" causality="output" variability="continuous" initial="exact" description="integral of u"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="fail_time" valueReference="3" causality="parameter" variability="fixed" initial="exact"><Real unit="s" start="1e9"/></ScalarVariable>
    <ScalarVariable name="fail_mode" valueReference="4" causality="parameter" variability="fixed" initial="exact" description="0 none, 1 discard, 2 error, 3 warning, 4 fatal, 5 terminate"><Integer start="0" min="0" max="5"/></ScalarVariable>
    <ScalarVariable name="max_step" valueReference="5" causality="parameter" variability="fixed" initial="exact"><Real unit="s" start="1e9"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
