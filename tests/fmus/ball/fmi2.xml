<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="ball" guid="{1b2f3a9c-7d4e-4f11-a0c2-6e5d4c3b2a10}"
  description="bouncing ball with a state event and a time event" generationTool="skidsteer-cosim tests"
  numberOfEventIndicators="1">
  <ModelExchange modelIdentifier="ball" canGetAndSetFMUstate="true" providesDirectionalDerivative="true"/>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="3"/>
  <ModelVariables>
    <ScalarVariable name="h" valueReference="1" causality="output" variability="continuous" initial="exact" description="height"><Real unit="m" start="1"/></ScalarVariable>
    <ScalarVariable name="der(h)" valueReference="2" causality="local" variability="continuous" initial="calculated"><Real unit="m/s" derivative="1"/></ScalarVariable>
    <ScalarVariable name="v" valueReference="3" causality="output" variability="continuous" initial="exact" description="velocity"><Real unit="m/s" start="0" reinit="true"/></ScalarVariable>
    <ScalarVariable name="der(v)" valueReference="4" causality="local" variability="continuous" initial="calculated"><Real unit="m/s2" derivative="3"/></ScalarVariable>
    <ScalarVariable name="g" valueReference="5" causality="parameter" variability="fixed" initial="exact" description="gravity"><Real unit="m/s2" start="9.81"/></ScalarVariable>
    <ScalarVariable name="e" valueReference="6" causality="parameter" variability="tunable" initial="exact" description="restitution"><Real start="0.7" min="0" max="1"/></ScalarVariable>
    <ScalarVariable name="t_push" valueReference="7" causality="parameter" variability="fixed" initial="exact" description="time of the push"><Real unit="s" start="1e9"/></ScalarVariable>
    <ScalarVariable name="dv_push" valueReference="8" causality="parameter" variability="fixed" initial="exact" description="velocity added at t_push"><Real unit="m/s" start="0"/></ScalarVariable>
    <ScalarVariable name="bounces" valueReference="9" causality="output" variability="discrete" initial="exact" description="number of bounces"><Integer start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies="1"/>
      <Unknown index="3" dependencies="3"/>
      <Unknown index="9" dependencies=""/>
    </Outputs>
    <Derivatives>
      <Unknown index="2" dependencies="3"/>
      <Unknown index="4" dependencies=""/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="2" dependencies="3"/>
      <Unknown index="4" dependencies="5"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
