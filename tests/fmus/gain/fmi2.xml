<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="gain" guid="{8c4e810f-3df3-4a00-8276-176fa3c9f000}"
  description="y = enable ? k*u + n : 0, and unit probes" generationTool="skidsteer-cosim tests"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="gain" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true" providesDirectionalDerivative="true"/>
  <UnitDefinitions>
    <Unit name="mm"><BaseUnit m="1" factor="0.001"/><DisplayUnit name="cm" factor="0.1"/></Unit>
    <Unit name="inch"><BaseUnit m="1" factor="0.0254"/></Unit>
    <Unit name="degC"><BaseUnit K="1" offset="273.15"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.01"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="1" causality="input" variability="continuous" description="gain input"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="n" valueReference="2" causality="input" variability="discrete" description="integer offset"><Integer start="0"/></ScalarVariable>
    <ScalarVariable name="enable" valueReference="3" causality="input" variability="discrete" description="output on"><Boolean start="true"/></ScalarVariable>
    <ScalarVariable name="k" valueReference="4" causality="parameter" variability="fixed" initial="exact" description="gain"><Real start="2" min="-100" max="100"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="5" causality="output" variability="continuous" initial="calculated" description="k*u + n"><Real/></ScalarVariable>
    <ScalarVariable name="L" valueReference="6" causality="input" variability="continuous" description="a length"><Real unit="mm" displayUnit="cm" start="0"/></ScalarVariable>
    <ScalarVariable name="L_inch" valueReference="7" causality="output" variability="continuous" initial="calculated" description="L in inch"><Real unit="inch"/></ScalarVariable>
    <ScalarVariable name="T" valueReference="8" causality="output" variability="constant" initial="exact" description="a temperature"><Real unit="degC" start="20"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="5" dependencies="1 2 3"/>
      <Unknown index="7" dependencies="6"/>
      <Unknown index="8" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="5" dependencies="1 2 3 4"/>
      <Unknown index="7" dependencies="6"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
